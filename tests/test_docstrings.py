"""Every public block function carries a numpydoc docstring with its equation and a
doctest example (``make test`` runs the examples with ``pytest --doctest-modules``)."""

import ast
import importlib
import inspect

import pytest

BLOCK_MODULES = (
    "stepper_control.frames",
    "stepper_control.reference",
    "stepper_control.learning",
    "stepper_control.kalman",
    "stepper_control.controllers",
    "stepper_sim.model.motor",
    "stepper_sim.model.mechanics",
    "stepper_sim.model.thermal",
    "stepper_sim.model.drive",
    "stepper_sim.model.sensors",
    "stepper_sim.model.plant",
)
"""The modules of the blocks (Makefile: DOCTESTED)."""


def public_blocks():
    """(module.function, function) of every ``@njit`` function in a block module's
    ``__all__``, found in its source (so also where numba is off)."""
    for name in BLOCK_MODULES:
        mod = importlib.import_module(name)
        for node in ast.parse(inspect.getsource(mod)).body:
            if not isinstance(node, ast.FunctionDef) or node.name not in mod.__all__:
                continue
            if any("njit" in ast.unparse(d) for d in node.decorator_list):
                yield f"{name}.{node.name}", getattr(mod, node.name)


def test_the_makefile_doctests_every_block_module():
    from conftest import ROOT

    text = (ROOT / "Makefile").read_text()
    for name in BLOCK_MODULES:
        assert "src/" + name.split(".")[0] + "/" + name.replace(".", "/") + ".py" in text, name


def test_every_block_module_has_public_blocks():
    assert len(list(public_blocks())) == 25


@pytest.mark.parametrize("name, fn", list(public_blocks()), ids=[n for n, _ in public_blocks()])
def test_a_public_block_function_has_parameters_equation_and_example(name, fn):
    doc = fn.__doc__ or ""
    for part in ("Parameters\n", ".. math::", "Examples\n", ">>> "):
        assert part in doc, f"{name}: no {part.strip()!r}"
