"""Engine mode: the blocks of the graph in lockstep in one process, without DDS.

This is the project's one sampling loop. At step k the plant measures, the
speed filter, the position controller and the current controller step, and
the plant applies the voltages -- the order of the node graph, with the same
block functions the nodes call one message at a time, so the numbers are the
same bit for bit. :func:`loop` is compiled as a whole; :func:`run_steps`
builds the blocks from validated parameters and runs it one chunk of steps at
a time; :func:`run_engine` hands each chunk to the bag and to the figures as
it comes, so a run of any length takes flat memory. ``stepper compare``,
``sweep``, ``robustness`` and ``bench`` all run through :func:`run_engine`.
"""

from __future__ import annotations

import contextlib
import os
import sys
from typing import NamedTuple

import numpy as np

from stepper_control.controllers import (
    CO,
    PO,
    current_params,
    current_step,
    position_params,
    position_step,
)
from stepper_control.jit import (
    JIT_COST,
    aot_build,
    aot_built,
    aot_find,
    aot_lock,
    bind,
    building,
    enabled,
    fallback,
    njit,
    plain_warning,
    recording,
)
from stepper_control.kalman import speed_filter_params, speed_filter_state, speed_filter_step
from stepper_control.laws import compiled_for, is_builtin
from stepper_interfaces import contract as c

from ..config import RECORDS, changed_values, validate_section
from ..errors import TripError, writing
from ..model.plant import (
    NOISE,
    SensorNoise,
    plant_advance,
    plant_fault,
    plant_measure,
    plant_params,
    plant_state,
    plant_true_state,
    trip_of,
)

__all__ = [
    "CHUNK_STEPS",
    "Blocks",
    "LoopBlocks",
    "Rows",
    "build_blocks",
    "loop",
    "loop_args",
    "loop_for",
    "run_steps",
    "collect_steps",
    "run_engine",
    "Columns",
    "run_columns",
    "columns",
]

MS = c.MEASUREMENTS


class LoopBlocks(NamedTuple):
    """The records and states that the compiled loop steps, block by block."""

    plant: object
    plant_state: object
    speed_filter: object
    speed_filter_state: object
    position: object
    position_state: object
    current: object
    current_state: object


class Rows(NamedTuple):
    """The per-step rows of a chunk, one row a step."""

    M: np.ndarray  # what the loop measures and estimates: contract.MEASUREMENTS
    P: np.ndarray  # the position controller's output: its layout's slots (PO)
    C: np.ndarray  # the current controller's output: its layout's slots (CO)
    T: np.ndarray  # the plant's true state: its layout's slots (TS)


Blocks = NamedTuple("Blocks", [*LoopBlocks.__annotations__.items(), ("noise", SensorNoise)])
Blocks.__doc__ = (
    """The four blocks of a run (the fields of :class:`LoopBlocks`) and the sensor noise."""
)


def for_loop(b: Blocks) -> LoopBlocks:
    """What :func:`loop` takes of the blocks: the records and states."""
    return LoopBlocks(*b[: len(LoopBlocks._fields)])


def build_blocks(params: dict) -> Blocks:
    """The blocks from validated parameters by node (:func:`stepper_sim.config.load_run`)."""
    pv = params[c.PLANT]
    plant = plant_params(pv)
    pos, pos_s = position_params(params[c.POSITION_CONTROLLER])
    cur, cur_s = current_params(params[c.CURRENT_CONTROLLER])
    return Blocks(
        plant=plant,
        plant_state=plant_state(plant, pv),
        speed_filter=speed_filter_params(params[c.SPEED_FILTER]),
        speed_filter_state=speed_filter_state(),
        position=pos,
        position_state=pos_s,
        current=cur,
        current_state=cur_s,
        noise=SensorNoise(pv["current_noise_std_A"], pv["seed"]),
    )


@njit(cache=True, nogil=True)
def loop(b, noise, rows, last):
    """The next n steps of the graph into ``rows`` (:class:`Rows` of n rows each).

    ``b``: the :class:`LoopBlocks`; ``noise``: the Hall channels' noise of each step,
    (n, 2) rows of :data:`~stepper_sim.model.plant.NOISE` [A]. Returns (steps done, fault
    code of :func:`~stepper_sim.model.plant.plant_fault`, 0 if none). After the run's
    ``last`` step the voltages are computed but not applied, as in the graph. It runs
    without the GIL, so that the bag of the chunk before is written meanwhile.
    """
    plant, plant_s, filt, filt_s = b.plant, b.plant_state, b.speed_filter, b.speed_filter_state
    pos, pos_s, cur, cur_s = b.position, b.position_state, b.current, b.current_state
    M, P, C, T = rows.M, rows.P, rows.C, rows.T
    n = len(M)
    for k in range(n):
        nz = noise[k]
        th_m, i_a, i_b = plant_measure(plant, plant_s, nz[NOISE.i_a_A], nz[NOISE.i_b_A])
        plant_true_state(plant, plant_s, T[k])
        th_hat, w_hat = speed_filter_step(filt, filt_s, th_m)
        po, co = P[k], C[k]
        position_step(pos, pos_s, th_m, w_hat, i_a, i_b, po)
        i_d_ref, i_q_ref, dlearn = po[PO.i_d_ref_A], po[PO.i_q_ref_A], po[PO.dlearning_A_s]
        current_step(cur, cur_s, th_m, w_hat, i_a, i_b, i_d_ref, i_q_ref, dlearn, co)
        m = M[k]
        m[MS.theta_rad], m[MS.i_a_A], m[MS.i_b_A] = th_m, i_a, i_b
        m[MS.theta_hat_rad], m[MS.omega_hat_rad_s] = th_hat, w_hat
        if last and k == n - 1:
            break
        plant_advance(plant, plant_s, co[CO.u_a_V], co[CO.u_b_V], i_d_ref, i_q_ref)
        fault = plant_fault(plant, plant_s)
        if fault != 0:
            return k + 1, fault
    return n, 0


CHUNK_STEPS = 16000
"""Steps run between two hand-overs to the bag and the figures (4 s simulated): the memory
of a run, whatever its length."""


_FIELDS = {
    c.PLANT: "plant",
    c.SPEED_FILTER: "speed_filter",
    c.POSITION_CONTROLLER: "position",
    c.CURRENT_CONTROLLER: "current",
}
"""Each node: the field of its record in :class:`Blocks`."""


def retuned(b: Blocks, values: dict, change) -> Blocks:
    """The blocks with ``change`` (:class:`~stepper_interfaces.live.Change`) applied: its
    node's values in ``values`` (by node, updated in place) validated as the node validates
    a change, and its record built again (:data:`~stepper_sim.config.RECORDS`); the
    states are kept, as the nodes keep theirs."""
    values[change.node] = changed_values(values, change)
    return b._replace(**{_FIELDS[change.node]: RECORDS[change.node](values[change.node])})


def _chunk_end(done: int, k: int, todo: list) -> tuple[int, bool]:
    """The steps of the next chunk (at most ``k``) and whether it holds its last step's
    advance for a plant change: a controller's change at step j takes effect at step j,
    the plant's over the interval of step j, after step j was measured."""
    ends = [(ch.step + 1, True) if ch.node == c.PLANT else (ch.step, False) for ch in todo]
    end, hold = min(ends, default=(done + k, False))
    return (end - done, hold) if end - done <= k else (k, False)


def _apply_due(b: Blocks, values: dict, todo: list, due, on_change) -> Blocks:
    """``b`` with the changes of ``todo`` for which ``due(change)`` holds applied, in order
    (and taken out of ``todo``)."""
    for ch in [ch for ch in todo if due(ch)]:
        b = retuned(b, values, ch)
        todo.remove(ch)
        if on_change is not None:
            on_change(ch)
    return b


def run_steps(params: dict, n: int, sink, chunk: int = CHUNK_STEPS, changes=(), on_change=None):
    """Steps 0..n-1 of the loop from validated parameters, ``chunk`` steps at a time.

    After each chunk ``sink(step0, M, P, C, T)`` gets its per-step rows (steps step0..):
    the measurements (:data:`~stepper_interfaces.contract.MEASUREMENTS`), the position and
    current controller outputs and the true state, cut at the step the drive tripped. The
    rows are valid during the call only. ``changes``
    (:class:`~stepper_interfaces.live.Change`, in the order they are applied) take effect
    at their steps as in the node graph; ``on_change(change)`` is told of each. Returns
    ``(steps done, trip)``: the :class:`~stepper_sim.errors.PlantTrip` or None.
    """
    b = build_blocks(params)
    todo = sorted(changes, key=lambda ch: ch.step)  # stable: in their order within a step
    m = max(1, min(n, chunk))
    buffers = _take_rows(m)
    try:
        return _run_chunks(b, params, n, m, buffers, sink, todo, on_change)
    finally:
        _SPARE.append(buffers)


def _run_chunks(b, params, n, m, buffers, sink, todo, on_change):
    """:func:`run_steps` in the row buffers ``buffers`` (:func:`_take_rows`)."""
    values = {node: dict(v) for node, v in params.items()}
    M, noise, P, C, T = buffers
    done, fault, run, advance = 0, 0, None, None
    while done < n and not fault:
        b = _apply_due(
            b, values, todo, lambda ch: ch.step == done and ch.node != c.PLANT, on_change
        )
        k, hold = _chunk_end(done, min(m, n - done), todo)
        last = hold or done + k == n
        args = loop_args(b, b.noise.rows(k, noise[:k]), M[:k], P[:k], C[:k], T[:k], last)
        if run is None:
            run = loop_for(b, args)
        steps, fault = run(*args)
        sink(done, M[:steps], P[:steps], C[:steps], T[:steps])
        done += steps
        if hold and not fault and done < n:  # the plant's changes, then step done-1's advance
            b = _apply_due(b, values, todo, lambda ch: ch.step == done - 1, on_change)
            advance = advance or _advance_fn(b)
            row = C[k - 1]
            u_a, u_b, i_d, i_q = row[CO.u_a_V], row[CO.u_b_V], row[CO.i_d_ref_A], row[CO.i_q_ref_A]
            fault = advance(b.plant, b.plant_state, u_a, u_b, i_d, i_q)
    trip = trip_of(b.plant, b.plant_state, fault, done) if fault else None
    return done, trip


_SPARE: list = []
"""Row buffers of the runs this process finished, for its next runs (:func:`_take_rows`)."""


def _take_rows(m: int) -> tuple:
    """Row buffers of ``m`` rows (M, noise, P, C, T), the rows zero: a finished run's, else
    new. A study's worker runs thousands of runs; fresh pages for each run's 6 MB of rows
    cost about 1,100 page faults, 2.7 ms of system time a run on the project's VM
    (docs/performance.md)."""
    while _SPARE:
        try:
            buffers = _SPARE.pop()
        except IndexError:  # another thread took the last one
            break
        if len(buffers[0]) == m:
            for x in (buffers[0], *buffers[2:]):
                x.fill(0.0)
            return buffers
    widths = (len(MS), len(NOISE), *_row_widths())
    return tuple(np.zeros((m, w)) for w in widths)


def _advance_fn(b: Blocks):
    """Step k's interval of the plant outside the loop: :func:`plant_advance`, then
    :func:`plant_fault`; the node's compiled functions."""
    adv = bind(plant_advance, b.plant, b.plant_state, 0.0, 0.0, 0.0, 0.0)
    flt = bind(plant_fault, b.plant, b.plant_state)

    def advance(p, s, u_a, u_b, i_d_ref, i_q_ref):
        adv(p, s, u_a, u_b, i_d_ref, i_q_ref)
        return flt(p, s)

    return advance


def loop_args(b: Blocks, noise, M, P, C, T, last: bool) -> tuple:
    """The arguments of :func:`loop` for the blocks ``b`` and the rows of a chunk."""
    return for_loop(b), noise, Rows(M, P, C, T), last


def loop_for(b: Blocks, args):
    """The compiled :func:`loop` for the blocks ``b`` and the arguments ``args`` of a call.

    For built-in laws it is the same source compiled ahead of time (:func:`build_ahead`):
    that process never imports numba nor its compiler's target context. It is
    used only when it was built for exactly the types of ``args``
    (:func:`stepper_control.jit.type_key`); otherwise numba's just-in-time loop runs.
    """
    pos, cur = b.position.law, b.current.law
    if not enabled:
        plain_warning()
    ahead = aot_find(loop, args) if is_builtin(pos) and is_builtin(cur) else None
    if ahead is not None:
        return ahead
    return compiled_for(
        loop,
        pos,
        cur,
        position_step=compiled_for(position_step, pos, cur),
        current_step=compiled_for(current_step, pos, cur),
    )


def collect_steps(params: dict, n: int):
    """:func:`run_steps` into whole arrays, for short runs: ``(M, P, C, T, trip)``."""
    parts = []
    _, trip = run_steps(params, n, lambda _k, *rows: parts.append([r.copy() for r in rows]))
    return (*(np.concatenate(x) for x in zip(*parts)), trip)


def run_engine(
    params: dict,
    duration_s: float,
    bag=None,
    compress: bool = True,
    run_info: dict | None = None,
    sinks=(),
    progress=None,
    changes=(),
) -> int:
    """Run the loop for ``duration_s`` of simulated time (stamps 0 .. duration inclusive)
    in flat memory, chunk by chunk, with the parameter ``changes``
    (:class:`~stepper_interfaces.live.Change`) applied at their steps.

    With ``bag`` (a folder) the run is recorded as the node graph records it, each applied
    change on ``/parameter_events``. Each of
    ``sinks`` (:class:`~stepper_sim.analysis.metrics.Figures`,
    :class:`~stepper_sim.analysis.plots.Trace`, :class:`Columns`) has ``add(cols)`` fed
    the :func:`columns` of each chunk; ``progress(steps done)`` is called after each.
    Returns the steps run. A drive trip raises :class:`~stepper_sim.errors.TripError`
    (after the fault is recorded).
    """
    writer = queue = None
    hint = f"the partial bag is left for `stepper bag repair {bag}`"
    if bag is not None:
        from ..bags.writer import OrderedWork, RunBag

        with writing("the bag", bag):
            writer = RunBag(bag, compress, run_info)
        queue = OrderedWork(1, 2, "bag-writer")

    times = np.empty(0)  # the chunk's t, in one buffer for the run

    def sink(step0, M, P, C, T):
        nonlocal times
        if writer is not None:  # written in a thread while the loop runs the next chunk
            with writing("the bag", bag, hint):
                queue.submit(None, writer.add, step0, *(x.copy() for x in (M, P, C, T)))
        if sinks:
            if len(times) < len(P):
                times = np.empty(len(P))
            cols = columns(P, C, T, step0, times[: len(P)])
            for s in sinks:
                s.add(cols)
        if progress is not None:
            progress(step0 + len(P))

    def on_change(ch):
        if writer is not None:  # after the rows of the chunks before, in the same thread
            with writing("the bag", bag, hint):
                queue.submit(None, writer.add_change, ch)

    trip = None
    try:
        n = round(duration_s / c.SAMPLE_TIME_S) + 1
        done, trip = run_steps(params, n, sink, changes=changes, on_change=on_change)
    finally:
        if writer is not None:
            _close_bag(queue, writer, trip, bag, hint)
    if trip is not None:
        raise TripError(f"{c.PLANT} stopped the run: {trip}")
    return done


def _close_bag(queue, writer, trip, bag, hint):
    """Write what is left and close the bag; the first write error is the one named."""
    with writing("the bag", bag, hint):
        try:
            queue.close()
        except OSError:
            with contextlib.suppress(OSError):
                writer.close(trip)  # what it can still write
            raise
        writer.close(trip)


class Columns:
    """A sink of :func:`run_engine` that keeps every column, for short runs and tests."""

    def __init__(self):
        self.parts: list[dict] = []

    def add(self, cols):
        self.parts.append({k: v.copy() for k, v in cols.items()})

    def columns(self) -> dict[str, np.ndarray]:
        """The columns of the whole run."""
        return {k: np.concatenate([p[k] for p in self.parts]) for k in self.parts[0]}


def run_columns(params: dict, duration_s: float, **kwargs) -> dict[str, np.ndarray]:
    """:func:`run_engine` with every column kept in memory (short runs): :func:`columns`
    of the whole run."""
    keep = Columns()
    run_engine(params, duration_s, sinks=(keep, *kwargs.pop("sinks", ())), **kwargs)
    return keep.columns()


def columns(P, C, T, step0: int = 0, t=None) -> dict[str, np.ndarray]:
    """Per-step outputs (rows: steps step0..) of the position controller, the current
    controller and the true state as named columns, prefixed ``pos.``, ``cur.`` and
    ``true.``, plus ``t`` [s]: (step0 + k) Ts, into ``t`` (len(P) floats) if given."""
    n = len(P)
    if t is None:
        t = np.empty(n)
    index = _INDEX[:n] if n <= len(_INDEX) else np.arange(n, dtype=np.float64)
    np.add(index, float(step0), out=t)  # integers: exact
    out = {"t": np.multiply(t, c.SAMPLE_TIME_S, out=t)}
    for (key, j), arr in zip(_COLUMN_SLOTS, (P, C, T)):
        out.update(zip(key, (arr[:, i] for i in j)))
    return out


_INDEX = np.arange(CHUNK_STEPS, dtype=np.float64)
_INDEX.flags.writeable = False
"""0, 1, .. as floats: a chunk's steps from its first, for its times."""

_COLUMN_SLOTS = tuple(
    (tuple(prefix + name for name in lay.slot._fields), tuple(lay.slot))
    for prefix, lay in (
        ("pos.", c.POSITION_OUTPUT_LAYOUT),
        ("cur.", c.CURRENT_OUTPUT_LAYOUT),
        ("true.", c.TRUE_STATE_LAYOUT),
    )
)
"""The column names of :func:`columns` and their slots, for P, C and T."""


def _builtin_pairings():
    """Validated parameters (defaults) of every pairing of the built-in laws the paper's
    sets use."""
    for pos_algo in ("pi", "adaptive_learning", "repetitive_pade", "repetitive_delay"):
        for cur_algo in sorted({"pi", pos_algo}):
            yield {
                c.PLANT: validate_section(c.PLANT),
                c.SPEED_FILTER: validate_section(c.SPEED_FILTER),
                c.POSITION_CONTROLLER: validate_section(
                    c.POSITION_CONTROLLER, {"algorithm": pos_algo}
                ),
                c.CURRENT_CONTROLLER: validate_section(
                    c.CURRENT_CONTROLLER, {"algorithm": cur_algo}
                ),
            }


def warm(params: dict | None = None):
    """Compile the loop and every block function (or load them from the cache) for ``params``,
    or for every pairing of the built-in laws the paper's sets use. The install step runs it,
    and so does a process run before it starts four nodes, which would compile at once; a
    process warms each pair of laws once (a study's worker, before each of its runs)."""
    for p in [params] if params is not None else _builtin_pairings():
        key = _laws_of(p)
        if key not in _WARM:  # the laws decide the compiled code's types: once per process
            collect_steps(p, 2)
            _WARM.add(key)


_WARM: set = set()
"""The laws :func:`warm` has run in this process (:func:`_laws_of`)."""


def _laws_of(params: dict) -> tuple:
    """The position and current laws of ``params`` and the modules that define them."""
    return tuple(
        (params[node]["algorithm"], tuple(params[node].get("law_modules", ())))
        for node in (c.POSITION_CONTROLLER, c.CURRENT_CONTROLLER)
    )


def build_ahead():
    """Compile ahead of time, for every pairing of :func:`warm`, :func:`loop` and every block
    function a node binds (:func:`stepper_control.jit.bind`), the bag reader's walk of
    a chunk and the figures' pass over one (:func:`~stepper_sim.analysis.metrics.accumulate`):
    the install step, about a minute. Returns the module's path."""
    from stepper_control.controllers import CurrentController, PositionController
    from stepper_control.kalman import SpeedFilter

    from ..analysis.metrics import kernel_examples
    from ..bags.records import MESSAGE_HEADER, message_records, put_messages
    from ..model.plant import MotorPlant

    entries = []
    for p in _builtin_pairings():
        b = build_blocks(p)
        rows = (np.zeros((2, w)) for w in (len(MS), *_row_widths()))
        entries.append((loop, loop_args(b, b.noise.rows(2), *rows, True)))
        with recording() as bound:
            MotorPlant(p[c.PLANT])
            SpeedFilter(p[c.SPEED_FILTER])
            PositionController(p[c.POSITION_CONTROLLER])
            CurrentController(p[c.CURRENT_CONTROLLER])
        entries += bound
    entries.append((message_records, (np.frombuffer(bytes(16), np.uint8),)))  # read-only
    head = np.zeros(1, MESSAGE_HEADER).view(np.uint8).reshape(1, -1)
    payload = np.frombuffer(bytes(1), np.uint8)  # read-only, as joined CDR bytes are
    lengths, src, out = np.ones(1, np.int64), np.zeros(1, np.int64), np.zeros(64, np.uint8)
    entries.append((put_messages, (head, lengths, src, payload, out, 0)))
    entries += kernel_examples()
    return aot_build(entries)


def _row_widths():
    return tuple(
        len(lay.slot)
        for lay in (c.POSITION_OUTPUT_LAYOUT, c.CURRENT_OUTPUT_LAYOUT, c.TRUE_STATE_LAYOUT)
    )


AOT_OPTIONAL = "STEPPER_AOT_OPTIONAL"
"""Set to 1, the install step goes on without the ahead-of-time module where it cannot be
built (no C compiler, no numba.pycc): a warning instead of exit status 1."""


def main(argv=None) -> int:
    """The install step: :func:`warm`, then :func:`build_ahead`. With ``--missing``: only
    if this source's ahead-of-time module was not built yet (after an edit, whose digest
    names a new cache). A failed build is one line on stderr and exit status 1 (``make``
    stops), or with ``STEPPER_AOT_OPTIONAL=1`` a warning and 0."""
    argv = sys.argv[1:] if argv is None else argv
    if "--missing" in argv and aot_built():
        return 0
    if not enabled:
        plain_warning()
        return 0
    try:
        with aot_lock(), building():
            if "--missing" in argv and aot_built():  # built while this one waited
                return 0
            warm()
            print(f"ahead of time: {build_ahead()}")
    except Exception as exc:  # noqa: BLE001 - pycc raises what its toolchain raises
        text = " ".join(str(exc).split()) or type(exc).__name__
        if os.environ.get(AOT_OPTIONAL) == "1":
            fallback(f"the ahead-of-time build failed ({text})", JIT_COST)
            return 0
        print(
            f"stepper: the ahead-of-time build failed: {text}; a C compiler (gcc) and "
            f"numba.pycc are needed, or set {AOT_OPTIONAL}=1 to go on without it",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    from stepper_sim.graph.engine import main as installed_main  # the module by its own name

    sys.exit(installed_main())
