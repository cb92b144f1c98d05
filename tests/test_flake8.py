"""ament_flake8 over the package's Python sources, with the ament configuration (colcon test)."""

from pathlib import Path

from ament_flake8.main import main_with_errors
import pytest

ROOT = Path(__file__).resolve().parent.parent
# explicit paths, so that a .venv, build/, install/ or out/ in the checkout is never scanned
PATHS = [str(ROOT / p) for p in ('maglev_ros', 'tests', 'benchmarks', 'launch', 'setup.py')]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=PATHS)
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
