"""The loop compiled ahead of time (the install step, :func:`stepper_sim.graph.engine.build_ahead`)
is numba's loop: the same numbers bit for bit, taken only for the types it was built for, run
without the GIL; and the records that scipy builds are kept on disk bit for bit."""

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from stepper_control import jit
from stepper_control.kalman import steady_state_gain
from stepper_control.reference import transition
from stepper_interfaces import contract as c
from stepper_sim.config import load_run
from stepper_sim.graph import engine

from conftest import CONFIG, ROOT

PAIRINGS = list(engine._builtin_pairings())


def chunk(b, n, seed_rows):
    rows = [np.zeros((n, w)) for w in (len(c.MEASUREMENTS), *engine._row_widths())]
    return engine.loop_args(b, seed_rows, *rows, False), rows


def ahead_of_time(b, args):
    return jit.aot_find(engine.loop, args)


@pytest.mark.parametrize(
    "params",
    PAIRINGS + [load_run(CONFIG / "adaptive_learning_n15.yaml", CONFIG / "motor.yaml")],
    ids=[
        f"{p['position_controller']['algorithm']}+{p['current_controller']['algorithm']}"
        for p in PAIRINGS
    ]
    + ["adaptive_learning_n15.yaml"],
)
def test_the_ahead_of_time_loop_is_numbas_loop_bit_for_bit(params):
    """800 steps (0.2 s, noise on) of every built-in pairing: rows and final states equal."""
    params = {k: dict(v) for k, v in params.items()}
    params["motor_plant"]["current_noise_std_A"] = 0.01
    runs = []
    for kind in ("ahead", "numba"):
        b = engine.build_blocks(params)
        args, rows = chunk(b, 800, b.noise.rows(800))
        fn = ahead_of_time(b, args)
        assert fn is not None, "built by the install step (python -m stepper_sim.graph.engine)"
        steps, fault = (fn if kind == "ahead" else engine.loop.dispatcher)(*args)
        assert (steps, fault) == (800, 0)
        runs.append((rows, [a for a in b.plant_state] + list(b.position_state)))
    (ra, sa), (rn, sn) = runs
    for a, n in zip(ra, rn):
        assert np.array_equal(a, n)
    assert np.abs(ra[1][:, 0]).max() > 0  # e_theta moved: the comparison saw a real run
    for a, n in zip(sa, sn):
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, n)


def test_the_ahead_of_time_loop_is_refused_for_other_types():
    """A Fortran-ordered row array, a read-only one, an int where the record has a float, or
    a record class of the same shape but another name: the key differs, numba's loop runs."""
    b = engine.build_blocks(PAIRINGS[0])
    args, rows = chunk(b, 4, b.noise.rows(4))
    assert ahead_of_time(b, args) is not None
    blocks, noise, chunk_rows, last = args
    fortran = np.asfortranarray(np.zeros((4, len(c.MEASUREMENTS))))
    assert ahead_of_time(b, (blocks, noise, chunk_rows._replace(M=fortran), last)) is None
    frozen = rows[1].copy()
    frozen.flags.writeable = False
    assert ahead_of_time(b, (blocks, noise, chunk_rows._replace(P=frozen), last)) is None
    as_int = blocks._replace(speed_filter=b.speed_filter._replace(ts=1))  # a float field
    assert ahead_of_time(b, (as_int, noise, chunk_rows, last)) is None
    twin = type(b.speed_filter).__name__ + "Twin"
    from typing import NamedTuple

    Twin = NamedTuple(twin, [(f, object) for f in b.speed_filter._fields])
    other = blocks._replace(speed_filter=Twin(*b.speed_filter))
    assert ahead_of_time(b, (other, noise, chunk_rows, last)) is None
    assert jit.type_key(True) != jit.type_key(1) != jit.type_key(1.0)
    with pytest.raises(TypeError):
        jit.type_key("text")


def test_the_ahead_of_time_loop_runs_without_the_gil():
    """While it runs 0.5 s in a thread, this thread keeps running: the largest gap between
    its samples stays far below the loop's run time (with the GIL held it would be all of it)."""
    b = engine.build_blocks(PAIRINGS[1])
    n = 100_000
    args, _ = chunk(b, n, b.noise.rows(n))
    fn = ahead_of_time(b, args)
    assert fn is not None
    t = threading.Thread(target=fn, args=args)
    samples = [time.perf_counter()]
    t.start()
    while t.is_alive():
        samples.append(time.perf_counter())
    t.join()
    run = samples[-1] - samples[0]
    assert run > 0.1
    assert np.diff(samples).max() < 0.5 * run


SCRIPT = """
import sys
from stepper_sim.config import load_run
from stepper_sim.graph.engine import run_columns
r = run_columns(load_run(sys.argv[1], sys.argv[2]), 0.5)
assert len(r["t"]) == 2001
print(" ".join(m for m in ("numba", "scipy") if m in sys.modules))
"""


@pytest.mark.parametrize("name", ["adaptive_learning_n15", "pi_baseline", "repetitive_delay"])
def test_an_engine_run_of_a_paper_set_imports_neither_numba_nor_scipy(name):
    cfg, motor = CONFIG / f"{name}.yaml", CONFIG / "motor.yaml"
    engine.build_blocks(load_run(cfg, motor))  # its records built once (and kept)
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(cfg), str(motor)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    assert out.stdout.strip() == ""


def test_stored_records_are_the_computed_ones_bit_for_bit(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    calls = []

    @jit.stored
    def build(a, b):
        calls.append((a, b))
        return np.array([[a / 3.0, np.sqrt(b)], [np.exp(a), 1e-300]])

    first = build(0.1, 2)
    again = build(0.1, 2)
    assert calls == [(0.1, 2)] and np.array_equal(first, again)
    assert first.tobytes() == again.tobytes()
    (kept,) = (tmp_path / "records").iterdir()
    build(0.1 + 1e-16, 2)  # another argument, to the last bit: computed
    assert len(calls) == 2 and len(list((tmp_path / "records").iterdir())) == 2
    assert build(0.1, 2).tobytes() == first.tobytes() and len(calls) == 2  # read once
    kept.write_bytes(b"not an array")  # a damaged file is computed again, and replaced
    afresh = jit.stored(build.__wrapped__)  # as another process finds it
    assert afresh(0.1, 2).tobytes() == first.tobytes() and len(calls) == 3
    assert np.load(kept).tobytes() == first.tobytes()
    with pytest.raises(TypeError, match="scalar"):
        build(np.zeros(2), 1)


def test_the_stored_scipy_builders_equal_scipy():
    from scipy.linalg import expm

    K = steady_state_gain(3, 2e4, 1e-7, 2.5e-4)
    assert K.tobytes() == steady_state_gain.__wrapped__(3, 2e4, 1e-7, 2.5e-4).tobytes()
    Phi = transition(12.0, 4.0, 2.5e-4)
    assert np.array_equal(Phi, transition.__wrapped__(12.0, 4.0, 2.5e-4))
    A = np.zeros((5, 5))
    A[0, 1] = A[1, 2] = 1.0
    A[2, :] = [-(12.0**3), -3 * 12.0**2, -3 * 12.0, 1.0, 0.0]
    A[3, 4], A[4, 3] = 1.0, -((2 * np.pi / 4.0) ** 2)
    np.testing.assert_allclose(Phi, expm(A * 2.5e-4), rtol=0, atol=0)


def test_a_module_that_does_not_load_leaves_numbas_functions_running(tmp_path, monkeypatch):
    """A damaged module (or one built against another numpy) warns once and is not used."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    jit.aot_path("broken").parent.mkdir(parents=True)
    jit.aot_path("broken").write_bytes(b"not a shared object")
    (tmp_path / "aot" / "broken.json").write_text("{}")
    assert jit.aot_built("broken")
    b = engine.build_blocks(PAIRINGS[0])
    args, _ = chunk(b, 4, b.noise.rows(4))
    with pytest.warns(RuntimeWarning, match="does not load"):
        assert jit.aot_find(engine.loop, args, "broken") is None
    assert jit.aot_find(engine.loop, args, "broken") is None  # told once


def test_a_module_being_rebuilt_stays_built_for_its_readers(monkeypatch):
    """The module of a source is built in a folder of its own and renamed into place: while
    a second build compiles, a reader (another checkout of the same source) still finds the
    module built, and the same file there; after it, the new file in its place."""
    from numba.pycc import CC

    from stepper_sim.bags.records import message_records

    module = "stepper_aot_rebuild_test"
    entries = [(message_records, (np.frombuffer(bytes(16), np.uint8),))]
    try:
        jit.aot_build(entries, module)
        before = jit.aot_path(module).stat().st_ino
        seen = []
        compile_ = CC.compile

        def compile_and_look(self):
            seen.append((jit.aot_built(module), jit.aot_path(module).stat().st_ino))
            return compile_(self)

        monkeypatch.setattr(CC, "compile", compile_and_look)
        jit.aot_build(entries, module)
        assert seen == [(True, before)]
        assert jit.aot_built(module) and jit.aot_path(module).stat().st_ino != before
        assert not list(jit.aot_path(module).parent.glob(f".{module}-build-*"))
    finally:
        jit.aot_path(module).unlink(missing_ok=True)
        jit._listing(module).unlink(missing_ok=True)


def test_missing_waits_for_a_build_under_way_and_builds_nothing_after_it(monkeypatch):
    """``--missing`` that finds no module while another build holds the lock waits for it,
    then finds the module that build made, and builds nothing itself."""
    answers = iter([False, True])  # not built at its first look; built once the lock is free
    monkeypatch.setattr(engine, "aot_built", lambda: next(answers))
    built = []
    monkeypatch.setattr(engine, "build_ahead", lambda: built.append("built") or "")
    monkeypatch.setattr(engine, "warm", lambda: built.append("warmed"))
    result = []
    with jit.aot_lock():  # the other build
        t = threading.Thread(target=lambda: result.append(engine.main(["--missing"])))
        t.start()
        t.join(0.5)
        assert t.is_alive()  # waits for the lock
    t.join(30)
    assert result == [0] and built == []
