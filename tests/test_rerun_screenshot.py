"""
Screenshots of the sample bags in the testbed's layout (headless rerun viewer, software Vulkan).

Each sample bag is converted (``maglev view BAG --rrd OUT --screenshot PNG --at S``) and shot
with the time cursor near its end; the plot areas must hold the series the layout promises, in
their colours (rerun_blueprint.COLOURS): the gap line (blue) in the gap view, the monitor level
(red) in its view, and the eigenvalue points (orange data, blue model) in the s-plane. Skips,
with the reason, where no Vulkan driver is installed (``make test`` installs Debian's
``mesa-vulkan-drivers`` where it can). About 25 s.
"""

from __future__ import annotations

from pathlib import Path
import subprocess

from maglev_ros.io.rerun_blueprint import COLOURS
from maglev_ros.io.rerun_screenshot import vulkan_available
import numpy as np
import pytest

pytest.importorskip('rerun')
pytestmark = pytest.mark.skipif(
    not vulkan_available(),
    reason='no Vulkan driver (apt-get install mesa-vulkan-drivers): rerun cannot render headless',
)
PIL = pytest.importorskip('PIL.Image')
BAGS = Path(__file__).resolve().parent.parent / 'bags'

# (x0, x1, y0, y1) as fractions of the image: the layout's column shares 3:2 and row shares
REGIONS = {
    'gap': (0.02, 0.58, 0.06, 0.26),
    's_plane': (0.61, 0.99, 0.06, 0.40),
    'level': (0.61, 0.99, 0.58, 0.72),
}


def _count(img: np.ndarray, region: str, colour: str, tol: int = 40) -> int:
    h, w, _ = img.shape
    x0, x1, y0, y1 = REGIONS[region]
    rows, cols = slice(int(y0 * h), int(y1 * h)), slice(int(x0 * w), int(x1 * w))
    part = img[rows, cols, :3].astype(int)
    diff = np.abs(part - np.array(COLOURS[colour])).max(axis=-1)
    return int(np.count_nonzero(diff < tol))


@pytest.mark.parametrize('bag,at', [('ramp_A', 18.0), ('ramp_B', 11.5)])
def test_sample_bag_screenshot_shows_the_story(tmp_path, maglev_cmd, bag, at):
    rrd, png = tmp_path / f'{bag}.rrd', tmp_path / f'{bag}.png'
    r = subprocess.run(
        maglev_cmd
        + ['view', str(BAGS / f'{bag}.mcap'), '--rrd', str(rrd), '--screenshot', str(png)]
        + ['--at', str(at)],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    img = np.asarray(PIL.open(png).convert('RGB'))
    assert img.shape[0] >= 700 and img.shape[1] >= 1200
    assert _count(img, 'gap', 'blue') > 300, 'no gap line in the gap view'
    assert _count(img, 'level', 'red') > 100, 'no level line in the monitor-level view'
    assert _count(img, 's_plane', 'orange', tol=60) + _count(img, 's_plane', 'blue') > 20
