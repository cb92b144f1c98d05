"""ament_pep257 over the package's Python sources, with the ament convention (``colcon test``)."""

from pathlib import Path

from ament_pep257.main import main
import pytest

ROOT = Path(__file__).resolve().parent.parent
# explicit paths, so that a .venv, build/, install/ or out/ in the checkout is never scanned
PATHS = [str(ROOT / p) for p in ('maglev_ros', 'tests', 'benchmarks', 'launch', 'setup.py')]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=PATHS)
    assert rc == 0, 'Found code style errors / warnings'
