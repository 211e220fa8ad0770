"""What each package's ``test/`` folder runs under ``colcon test``: unit tests of this
folder in a fresh pytest, with the repository's ``pytest.ini`` and ``conftest.py``."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_unit_tests(files) -> None:
    """Run the unit tier of ``files`` (names in this folder); fail with their output."""
    paths = [str(ROOT / "tests" / f) for f in files]
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-m", "unit", "-p", "no:cacheprovider", *paths],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert " passed" in r.stdout.splitlines()[-1]
