"""
maglev: command line of the maglev_ros testbed (dispatches to maglev_ros.commands.*).

User errors (:class:`maglev_ros.params.ConfigError`) are printed as one line and exit with
status 2; no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from maglev_ros.params import ConfigError

# sub-command -> (module, one-line help); modules are imported lazily so that `maglev analyze`
# does not pay for rclpy or rerun imports
COMMANDS = {
    'analyze': (
        'maglev_ros.commands.analyze',
        "critical speeds, the study's tables, figures, log analysis",
    ),
    'run': ('maglev_ros.commands.run', 'run the testbed graph (every node its own process)'),
    'replay': ('maglev_ros.commands.replay', 'publish a recorded MCAP log on its topics'),
    'view': ('maglev_ros.commands.view', 'live rerun view, or convert an MCAP log to .rrd'),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(prog='maglev', description=__doc__.strip().splitlines()[0])
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name, (_, help_) in COMMANDS.items():
        sub.add_parser(name, help=help_, add_help=False)
    if not argv or argv[0] in ('-h', '--help'):
        parser.print_help()
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        parser.print_usage(sys.stderr)
        print(
            f"maglev: error: unknown command '{name}' (choose from {', '.join(COMMANDS)})",
            file=sys.stderr,
        )
        return 2
    # One BLAS thread, for this process and the node processes it starts: the commands work on
    # small matrices, where OpenBLAS worker threads make the batched expm of `maglev analyze`
    # ~30x slower on a shared 2-core machine (sampled figure 18.5 s vs 0.6 s). OpenBLAS reads it
    # once, when numpy loads, so it is set here, before the command's module imports numpy.
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    module = importlib.import_module(COMMANDS[name][0])
    try:
        return int(module.main(rest) or 0)
    except ConfigError as exc:
        print(f'maglev {name}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
