"""``colcon test`` of stepper_interfaces: the unit tests of the repository's tests/ for it.

The tests live once, at the top of the repository (``make test`` runs all of them); this
file runs those of this package in a fresh pytest, with the repository's ``pytest.ini``
and ``conftest.py``, so that ``colcon test`` reports them per package.
"""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
TESTS = ("test_cdr.py", "test_contract_and_params.py")


def test_the_unit_tests_of_this_package_pass():
    files = [str(ROOT / "tests" / f) for f in TESTS]
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-m", "unit", "-p", "no:cacheprovider", *files],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert " passed" in r.stdout.splitlines()[-1]
