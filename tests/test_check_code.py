"""The structural check that ``make test`` runs (scripts/check_code.py) finds an import
cycle and a literal index into a signal array, and passes on this tree."""

import importlib.util

import pytest

from conftest import ROOT


@pytest.fixture
def check(monkeypatch, tmp_path):
    spec = importlib.util.spec_from_file_location("check_code", ROOT / "scripts/check_code.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr(mod, "ROOT", tmp_path)
    monkeypatch.setattr(mod, "SRC", tmp_path / "src")
    return mod


def write(root, rel, text):
    f = root / "src" / rel
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(text)


def test_this_tree_passes():
    spec = importlib.util.spec_from_file_location("check_code", ROOT / "scripts/check_code.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main() == 0


def test_a_registry_cycle_is_found(check, tmp_path, capsys):
    write(tmp_path, "stepper_control/stepper_control/__init__.py", "")
    write(tmp_path, "stepper_control/stepper_control/laws/__init__.py", "from . import pi\n")
    write(
        tmp_path,
        "stepper_control/stepper_control/laws/pi.py",
        "from . import register\n\ndef f():\n    import os\n",
    )
    assert check.main() == 1
    assert (
        "import cycle: stepper_control.laws -> stepper_control.laws.pi" in capsys.readouterr().out
    )


def test_a_registry_of_its_own_is_no_cycle(check, tmp_path):
    write(tmp_path, "stepper_control/stepper_control/__init__.py", "")
    write(tmp_path, "stepper_control/stepper_control/laws/__init__.py", "from . import pi\n")
    write(tmp_path, "stepper_control/stepper_control/laws/registry.py", "X = 1\n")
    write(tmp_path, "stepper_control/stepper_control/laws/pi.py", "from .registry import X\n")
    assert check.main() == 0


@pytest.mark.parametrize(
    "line, found",
    [
        ("out[3] = e", True),
        ("M[:, 1:3] = e", True),
        ("x = M[k, -1]", True),
        ("out[PO.e_theta_rad] = e", False),
        ("x = M[:, ms.i_a_A : ms.i_b_A + 1]", False),
        ("work[0] = e", False),  # not a signal row
    ],
)
def test_a_literal_index_into_a_signal_row_is_found(check, tmp_path, capsys, line, found):
    write(tmp_path, "stepper_control/stepper_control/__init__.py", "")
    write(
        tmp_path,
        "stepper_control/stepper_control/block.py",
        f"def f(out, M, work, e, k):\n    {line}\n",
    )
    assert check.main() == (1 if found else 0)
    assert ("index a signal by its slot" in capsys.readouterr().out) is found


def _sim(tmp_path):
    for pkg in ("stepper_sim", "stepper_sim/model", "stepper_sim/cli"):
        write(tmp_path, f"stepper_sim/{pkg}/__init__.py", "")


@pytest.mark.parametrize(
    "module, line, found",
    [
        ("model/motor.py", "def f():\n    from ..cli import main\n", True),  # inside a function
        ("model/motor.py", "from stepper_sim.cli import main\n", True),
        ("cli/main.py", "from ..model import motor\n", False),  # down: allowed
        ("model/drive.py", "from .motor import f\n", False),  # the same layer
    ],
)
def test_an_import_up_the_layers_is_found(check, tmp_path, capsys, module, line, found):
    _sim(tmp_path)
    write(tmp_path, "stepper_sim/stepper_sim/model/motor.py", "def f():\n    pass\n")
    write(tmp_path, "stepper_sim/stepper_sim/cli/main.py", "def main():\n    pass\n")
    write(tmp_path, f"stepper_sim/stepper_sim/{module}", line)
    assert check.main() == (1 if found else 0)
    assert (
        "upward import: stepper_sim.model.motor -> stepper_sim.cli" in capsys.readouterr().out
    ) is found


def test_a_module_in_no_layer_is_found(check, tmp_path, capsys):
    _sim(tmp_path)
    write(tmp_path, "stepper_sim/stepper_sim/helpers.py", "X = 1\n")
    assert check.main() == 1
    assert "stepper_sim.helpers: in no layer" in capsys.readouterr().out


@pytest.mark.parametrize(
    "text, found", [("r'''\\frac{2 t_d}{T_s}'''\n", False), ("'''\frac'''\n", True)]
)
def test_a_control_character_in_a_source_is_found(check, tmp_path, capsys, text, found):
    write(tmp_path, "stepper_control/stepper_control/__init__.py", "")
    write(tmp_path, "stepper_control/stepper_control/block.py", text)
    assert check.main() == (1 if found else 0)
    assert ("block.py:1: control character U+000C" in capsys.readouterr().out) is found


@pytest.mark.parametrize(
    "lines, decorator, found", [(80, "", False), (81, "", True), (81, "@njit\n", False)]
)
def test_a_long_function_is_found(check, tmp_path, capsys, lines, decorator, found):
    write(tmp_path, "stepper_control/stepper_control/__init__.py", "")
    body = "".join(f"    x{i} = {i}\n" for i in range(lines - 1))
    write(tmp_path, "stepper_control/stepper_control/block.py", f"{decorator}def f():\n{body}")
    assert check.main() == (1 if found else 0)
    assert ("block.py:" in capsys.readouterr().out) is found


def test_a_cycle_through_an_import_inside_a_function_is_found(check, tmp_path, capsys):
    """compare imported robustness inside a function, and robustness compare at the top:
    a cycle all the same."""
    _sim(tmp_path)
    write(tmp_path, "stepper_sim/stepper_sim/studies/__init__.py", "")
    write(tmp_path, "stepper_sim/stepper_sim/studies/a.py", "def f():\n    from .b import X\n")
    write(tmp_path, "stepper_sim/stepper_sim/studies/b.py", "from . import a\nX = 1\n")
    assert check.main() == 1
    out = capsys.readouterr().out
    assert "import cycle: stepper_sim.studies.a -> stepper_sim.studies.b" in out, out


@pytest.mark.parametrize(
    "line, found",
    [
        ("from .b import _scaled\n", True),
        ("from . import b\n\ndef f():\n    return b._scaled\n", True),
        ("from . import b as other\n\nY = other._scaled\n", True),
        ("from .b import scaled\n", False),
        ("from .b import __all__\n", False),  # a dunder is no private name
        ("import argparse\n\nA = argparse._SubParsersAction\n", False),  # not the packages'
    ],
)
def test_an_import_of_another_modules_private_name_is_found(check, tmp_path, capsys, line, found):
    _sim(tmp_path)
    write(tmp_path, "stepper_sim/stepper_sim/studies/__init__.py", "")
    write(
        tmp_path,
        "stepper_sim/stepper_sim/studies/b.py",
        "def _scaled():\n    pass\n\ndef scaled():\n    pass\n\n__all__ = ['scaled']\n",
    )
    write(tmp_path, "stepper_sim/stepper_sim/studies/a.py", line)
    assert check.main() == (1 if found else 0)
    said = "stepper_sim.studies.b._scaled: a private name" in capsys.readouterr().out
    assert said is found
