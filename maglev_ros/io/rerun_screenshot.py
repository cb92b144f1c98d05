"""
Screenshots of a recording in the testbed's layout, from a headless rerun viewer (no rclpy).

``rerun --screenshot-to`` shoots before a large file has loaded, so this uses rerun 0.41's
``rerun.experimental.ViewerClient``: spawn a headless viewer, open the ``.rrd``, move the time
cursor, wait, save. It needs a Vulkan driver; on Debian the software one, ``mesa-vulkan-drivers``
(llvmpipe), is enough (``make test`` installs it where it can).
"""

from __future__ import annotations

import os
from pathlib import Path
import socket
import time

__all__ = ['ScreenshotError', 'vulkan_available', 'screenshot']

VULKAN_ICD_DIRS = ('/usr/share/vulkan/icd.d', '/etc/vulkan/icd.d')


class ScreenshotError(RuntimeError):
    """The viewer could not be started or did not save the screenshot."""


def vulkan_available() -> bool:
    """Whether a Vulkan driver is installed (an ICD file in the standard places)."""
    return any(Path(d).is_dir() and any(Path(d).glob('*.json')) for d in VULKAN_ICD_DIRS)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def screenshot(
    rrd: str | Path,
    png: str | Path,
    at_seconds: float | None = None,
    *,
    settle: float = 4.0,
    timeline: str = 'sim_time',
) -> Path:
    """
    Save a screenshot of ``rrd`` in its own layout with the time cursor at ``at_seconds``.

    Parameters
    ----------
    rrd : path
        A recording written by :class:`maglev_ros.io.rerun_view.RerunView`.
    png : path
        Output file.
    at_seconds : float, optional
        Cursor on ``timeline`` (s); default: where the viewer puts it.
    settle : float, s
        Wait after opening (the software renderer needs a few seconds for a 19 s recording).
    timeline : str
        Timeline of the cursor.

    Returns
    -------
    Path
        ``png``.

    Raises
    ------
    ScreenshotError
        No viewer, no Vulkan driver, or no file written.

    """
    import rerun.experimental as rx

    from maglev_ros.io.rerun_view import viewer_executable

    rrd, png = Path(rrd), Path(png)
    if not rrd.is_file():
        raise ScreenshotError(f'{rrd}: no such file')
    png.parent.mkdir(parents=True, exist_ok=True)
    # the viewer inherits the environment: its per-frame INFO/WARN lines (software renderer)
    # would flood the caller's terminal
    quiet = 'RUST_LOG' not in os.environ
    if quiet:
        os.environ['RUST_LOG'] = 'error'
    try:
        client = rx.ViewerClient.spawn(
            headless=True,
            port=_free_port(),
            hide_welcome_screen=True,
            executable_path=viewer_executable(),
        )
    except Exception as exc:  # noqa: BLE001 - any failure to start is reported the same way
        raise ScreenshotError(f'headless rerun viewer did not start: {exc}') from None
    finally:
        if quiet:
            del os.environ['RUST_LOG']
    try:
        client.open(str(rrd.resolve()))
        time.sleep(settle)
        if at_seconds is not None:
            client.set_time(timeline, duration=float(at_seconds), play_state='paused')
            time.sleep(1.0)
        client.save_screenshot(str(png.resolve()))
    except Exception as exc:  # noqa: BLE001
        raise ScreenshotError(f'screenshot of {rrd} failed: {exc}') from None
    finally:
        try:
            client.quit()
        except Exception:  # noqa: BLE001 - the viewer may be gone already
            pass
    if not png.is_file():
        raise ScreenshotError(f'the viewer wrote no {png}')
    return png
