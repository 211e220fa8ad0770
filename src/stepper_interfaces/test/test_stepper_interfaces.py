"""``colcon test`` of stepper_interfaces: the unit tests of the repository's tests/ that cover it.

The tests live once, at the top of the repository (``make test`` runs all of them); this
file runs those of this package (``tests/package_tests.py``), so that ``colcon test``
reports them per package.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "tests"))
from package_tests import run_unit_tests  # noqa: E402


def test_the_unit_tests_of_this_package_pass():
    run_unit_tests(("test_cdr.py", "test_contract_and_params.py"))
