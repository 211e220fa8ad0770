"""``stepper tune``: gains of a controller set that hold over an envelope of plants.

Optuna asks for trials (TPE, multivariate, seeded) and keeps the study in a database
(SQLite in the output folder by default, or any SQLAlchemy URL Optuna takes); each trial
runs the set, with the trial's values, on the nominal motor and on every plant of the
envelope, as engine runs on the project's Dask cluster. A drive trip on any plant makes the
trial infeasible through Optuna's constraints (never a penalty value); the objectives, the
worst RMS of e_theta (21) and the worst RMS of e_iq across the plants, are minimised
together, and the result is their Pareto front.

On one worker thread the trials run one after the other, each asked once the one before
is told: with a seed, a study is repeatable, trial for trial. On several, they run
asynchronously: a trial is told as soon as its last plant has run, and the next is asked
at once, so that no worker waits for the slowest run of a batch or for the main process
(Optuna's constant liar keeps the trials in flight apart); the trials then depend on which
run finished first, so a seeded study of several workers is not repeated exactly.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
from dataclasses import dataclass
from pathlib import Path

from stepper_interfaces import contract as c
from stepper_interfaces.params import ParameterError, did_you_mean

from ..config import NODE_SPECS, load_param_file, load_run, with_overrides
from ..errors import ConfigError
from ..specs import StudySpec
from .jobs import cluster, make_job, outcome, run_batch, run_on, slots
from .plants import Variants, default_envelope, plant_cases, read_study_file
from .progress import Progress
from .tunereport import feasible, reference, write_outputs

__all__ = ["DEFAULT_TUNED", "SPAN", "Dim", "default_space", "load_space", "tune"]

DEFAULT_TUNED = {
    c.POSITION_CONTROLLER: ("k_theta", "k_omega", "k_v", "mu_q", "beta"),
    c.CURRENT_CONTROLLER: ("k_id", "k_iq", "mu_alpha", "mu_delta", "beta"),
    c.SPEED_FILTER: ("bandwidth_hz",),
}
"""The parameters searched by default, where the set has them: the position loop's gains,
the current loops' gains, the learning rates, beta of the Pade sets, the filter's cut-off."""

SPAN = 10.0
"""The default range of a parameter: its value in the set divided and multiplied by SPAN,
within its spec's range (log scale for a positive value, linear for a negative one)."""

STUDY_DB = "study.db"
"""The study's SQLite file in the output folder (the default storage)."""


@dataclass(frozen=True)
class Dim:
    """One searched (or fixed) parameter ``node.param``: its range, and its scale."""

    key: str
    low: float
    high: float
    log: bool
    fixed: float | None = None


def _specs(params: dict, node: str) -> dict:
    return {s.name: s for s in NODE_SPECS[node](params[node], f"{node}: ")}


def default_space(params: dict) -> dict[str, Dim]:
    """The default search space of a set's validated ``params`` (:data:`DEFAULT_TUNED`)."""
    space = {}
    for node, names in DEFAULT_TUNED.items():
        specs = _specs(params, node)
        for name in names:
            if name not in params[node] or not specs[name].tunable:
                continue
            spec, v = specs[name], float(params[node][name])
            lo = -math.inf if spec.lo is None else spec.lo
            hi = math.inf if spec.hi is None else spec.hi
            if v > 0:
                space[f"{node}.{name}"] = Dim(
                    f"{node}.{name}", max(lo, v / SPAN), min(hi, v * SPAN), True
                )
            elif v < 0:
                space[f"{node}.{name}"] = Dim(
                    f"{node}.{name}", max(lo, v * SPAN), min(hi, v / SPAN), False
                )
    return space


def load_space(path, params: dict) -> dict[str, Dim]:
    """The default space changed by a space file: ``node.param: [low, high]`` narrows (or,
    for a parameter not in the default, adds) a range; ``node.param: value`` fixes it. A
    structural or unknown parameter, or a range outside the spec, raises :class:`ConfigError`
    naming the parameter and the rule."""
    space = default_space(params)
    doc = read_study_file(path)
    if not isinstance(doc, dict) or not doc:
        raise ConfigError(f"{path}: expected a map of node.parameter to [low, high] or a value")
    for key, entry in doc.items():
        space[key] = _space_entry(path, key, entry, params)
    return space


def _space_entry(path, key, entry, params) -> Dim:
    node, _, name = str(key).partition(".")
    where = f"{path}: {key}"
    nodes = (c.SPEED_FILTER, c.POSITION_CONTROLLER, c.CURRENT_CONTROLLER)
    if node == c.PLANT:
        raise ConfigError(f"{where}: the plant is not tuned (its envelope varies it: --envelope)")
    if node not in nodes or not name:
        raise ConfigError(f"{where}: expected NODE.PARAMETER, NODE one of {', '.join(nodes)}")
    specs = _specs(params, node)
    if name not in specs:
        raise ConfigError(
            f"{where}: unknown parameter of {node} for this set{did_you_mean(name, specs)}"
        )
    spec = specs[name]
    if not spec.tunable or spec.kind not in (int, float):
        raise ConfigError(f"{where}: structural (fixed at start-up, not a gain): not tunable")

    def number(x) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

    try:
        if isinstance(entry, list):
            if len(entry) != 2 or not all(number(x) for x in entry):
                raise ConfigError(
                    f"{where}: {entry!r}: a range is two numbers [low, high] (not quoted)"
                )
            if not entry[0] < entry[1]:
                raise ConfigError(f"{where}: {entry!r}: a range is [low, high] with low < high")
            lo, hi = (float(spec.validate(float(x), f"{where}: ")) for x in entry)
            return Dim(key, lo, hi, lo > 0)
        if not number(entry):
            raise ConfigError(f"{where}: {entry!r}: a fixed value is a number (not quoted)")
        value = float(spec.validate(entry, f"{where}: "))
    except ParameterError as exc:
        raise ConfigError(f"{exc} (the spec's rule: {spec.rule()})") from None
    return Dim(key, value, value, False, fixed=value)


def _plants(study: StudySpec, config, envelope) -> dict[str, dict]:
    """The envelope's plants (the default, or a variants file's draws with the nominal
    plant), each checked against the set before anything runs."""
    if envelope is None:
        plants = default_envelope(load_param_file(study.motor, (c.PLANT,))[c.PLANT])
    else:
        plants = plant_cases(study, Variants(Path(envelope)))[2]
    base = load_run(config, study.motor)
    for name, ov in plants.items():
        try:
            with_overrides(base, ov)
        except ConfigError as exc:
            raise ConfigError(f"plant {name}: {exc}") from None
    return plants


def _figures(results: dict) -> dict:
    """What a trial keeps of its runs, and its objectives: the worst RMS of e_theta and
    of e_iq over the plants that ran, and its count of trips."""
    runs = {p: _kept(r) for p, r in results.items()}
    ok = [r for r in runs.values() if "error" not in r]
    return {
        "runs": runs,
        "trips": sum(1 for r in runs.values() if r.get("trip")),
        "failed": [
            f"{p}: {r['error']}" for p, r in runs.items() if "error" in r and not r.get("trip")
        ],
        "e_theta": max((r["e_theta"] for r in ok), default=math.inf),
        "e_iq": max((r["e_iq"] for r in ok), default=math.inf),
        "bus": sum(1 for r in ok if r.get("bus")),
        "pm": min((r["pm"] for r in runs.values() if "pm" in r), default=None),
    }


def run_with_margin(job) -> list:
    """A plant's run (:func:`~stepper_sim.studies.jobs.run_batch` of one job) with the
    smallest phase margin of the set's loops on that plant (``phase_margin_deg``,
    linearised, :mod:`~stepper_sim.studies.loops`; -inf where a loop has no crossover or
    margin): what ``--min-phase-margin`` bounds. Runs in a Dask worker."""
    from .jobs import job_spec
    from .loops import LOOPS, loop_systems, margins

    ((name, r),) = run_batch([job], True)
    params = job_spec(job).params
    theta = params[c.POSITION_CONTROLLER]["reference_offset_rad"]
    loops = loop_systems(params, theta, loops=LOOPS)
    pms = [margins(x).get("phase_margin_deg") for x in loops.values()]
    worst = min(-math.inf if x is None else x for x in pms)
    return [(name, {**r, "phase_margin_deg": worst})]


def _kept(r: dict) -> dict:
    if "error" in r:
        kept = {"error": r["error"], "trip": bool(r.get("trip"))}
        return {**kept, **({"pm": r["phase_margin_deg"]} if "phase_margin_deg" in r else {})}
    return {
        "e_theta": r["rms_e_theta_rad"],
        "e_iq": r["rms_e_iq_A"],
        "bus": bool(r.get("bus_voltage_limit_hit")),
        **({"pm": r["phase_margin_deg"]} if "phase_margin_deg" in r else {}),
    }


@dataclass
class Setup:
    """What a tuning study runs on: the set, its values, the space, the envelope, the
    objective and where the results go."""

    study: StudySpec
    config: Path
    params: dict
    space: dict
    plants: dict
    trials: int
    objective: str = "both"
    max_e_iq: float | None = None
    seed: int | None = None
    storage: str = ""
    max_e_theta: float | None = None
    min_phase_margin: float | None = None
    e_theta_limit: float = math.inf  # the bound in force (:func:`e_theta_bound`), once known

    def e_iq_bound(self) -> float | None:
        """The bound on the worst RMS of e_iq [A]: ``--max-e-iq``, or with ``--objective
        theta`` :data:`THETA_E_IQ_BOUND` where it is not given; None: no bound."""
        if self.max_e_iq is None and self.objective == "theta":
            return THETA_E_IQ_BOUND
        return self.max_e_iq


THETA_E_IQ_BOUND = 0.5
"""The default bound on the worst RMS of e_iq [A] of ``--objective theta``."""

E_THETA_FACTOR = 10.0
"""The default bound on a trial's worst RMS of e_theta: this many times the set's own
values' RMS e_theta on the nominal plant (a trial that tracks ten times worse than the set
it starts from is no tuning of it)."""

E_THETA_SHARE = 0.05
"""Where the set's own values trip on the nominal plant: the bound is this share of the
reference's amplitude (0.06 rad for the paper's 1.2 rad)."""


def e_theta_bound(setup: Setup, ref: dict) -> tuple[float, str]:
    """The bound on a trial's worst RMS of e_theta [rad], and where it comes from:
    ``--max-e-theta``, else :data:`E_THETA_FACTOR` times the set's own nominal e_theta,
    else :data:`E_THETA_SHARE` of the reference's amplitude."""
    if setup.max_e_theta is not None:
        return setup.max_e_theta, "--max-e-theta"
    nominal = ref["runs"].get("nominal", {})
    if "e_theta" in nominal:
        return E_THETA_FACTOR * nominal["e_theta"], (
            f"{E_THETA_FACTOR:g} x the set's own RMS e_theta on the nominal plant "
            f"({nominal['e_theta']:.3e} rad)"
        )
    amplitude = float(setup.params[c.POSITION_CONTROLLER]["reference_amplitude_rad"])
    return E_THETA_SHARE * amplitude, (
        f"{E_THETA_SHARE:.0%} of the reference's amplitude ({amplitude:g} rad; the set's own "
        "values do not run on the nominal plant)"
    )


def _evaluate(client, setup: Setup, batch: list[dict]) -> list[dict]:
    """Run every plant for each trial's overrides in ``batch``, on the cluster; the
    :func:`_figures` of each, in the batch's order."""
    jobs = [
        make_job(f"{i}|{p}", setup.study, setup.config, None, {**ov, **trial})
        for i, trial in enumerate(batch)
        for p, ov in setup.plants.items()
    ]
    out: list[dict] = [{} for _ in batch]

    def record(_job, name, r):
        i, _, plant = name.partition("|")
        out[int(i)][plant] = r

    run_on(client, jobs, True, record, batch=lambda left, slots: 1)
    return [_figures(r) for r in out]


def _open(setup: Setup, resume: bool):
    """The Optuna study in its storage: created, or loaded with ``resume``; a storage that
    cannot be opened, or a study there already without ``resume``, raises ConfigError."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    name = f"tune_{setup.config.stem}"
    sampler = optuna.samplers.TPESampler(seed=setup.seed, multivariate=True, constant_liar=True)
    try:
        storage = optuna.storages.RDBStorage(setup.storage)
    except Exception as exc:  # a bad URL, a missing driver, an unreachable server
        raise ConfigError(f"--storage {setup.storage}: {' '.join(str(exc).split())}") from None
    names = {s.study_name for s in optuna.get_all_study_summaries(storage)}
    if resume and name not in names:
        raise ConfigError(f"--resume: no study {name!r} in {setup.storage}")
    if not resume and name in names:
        raise ConfigError(
            f"a study {name!r} is in {setup.storage} already: --resume goes on with it, or "
            "give another --out or --storage"
        )
    directions = ["minimize", "minimize"] if setup.objective == "both" else ["minimize"]
    if resume:
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
        _same_settings(study, setup)
        return study
    study = optuna.create_study(
        study_name=name, storage=storage, sampler=sampler, directions=directions
    )
    study.set_user_attr("stepper", _about(setup))
    own = {  # the set's own values first, where the space holds them
        k: float(setup.params[k.partition(".")[0]][k.partition(".")[2]])
        for k, d in setup.space.items()
        if d.fixed is None
    }
    own = {k: v for k, v in own.items() if setup.space[k].low <= v <= setup.space[k].high}
    if own:
        study.enqueue_trial(own)
    return study


def _about(setup: Setup) -> dict:
    """The settings a study keeps (its ``stepper`` user attribute), as JSON has them."""
    import json

    return json.loads(
        json.dumps(
            {
                "config": str(Path(setup.config).resolve()),
                "motor": str(Path(setup.study.motor).resolve()),
                "duration_s": setup.study.duration_s,
                "plants": setup.plants,
                "space": {k: [d.low, d.high, d.log, d.fixed] for k, d in setup.space.items()},
                "objective": setup.objective,
                "max_e_iq_A": setup.max_e_iq,
                "max_e_theta_rad": setup.max_e_theta,
                "min_phase_margin_deg": setup.min_phase_margin,
                "seed": setup.seed,
            }
        )
    )


SETTING_OPTIONS = {
    "config": "--config",
    "motor": "--motor",
    "duration_s": "--duration",
    "plants": "--envelope",
    "space": "--space",
    "objective": "--objective",
    "max_e_iq_A": "--max-e-iq",
    "max_e_theta_rad": "--max-e-theta",
    "min_phase_margin_deg": "--min-phase-margin",
    "seed": "--seed",
}
"""The option that sets each of a study's kept settings."""


def _same_settings(study, setup: Setup):
    """``--resume`` goes on with the study as it was made: an option that differs from the
    study's kept settings raises :class:`ConfigError` naming it and both values."""
    kept = study.user_attrs.get("stepper", {})
    now = _about(setup)
    for key, option in SETTING_OPTIONS.items():
        if key in kept and kept[key] != now[key]:
            if key in ("plants", "space"):
                was, is_ = "the study's", "another"
            else:
                was, is_ = repr(kept[key]), repr(now[key])
            raise ConfigError(
                f"--resume: {option} differs from the study's ({is_} against {was}): a "
                "study goes on with the settings it was made with; give them as they were, "
                "or another --out or --storage for a new study"
            )


def _ask(study, setup: Setup):
    """One trial: its Optuna trial and its ``node.param`` overrides."""
    trial = study.ask()
    values = {}
    for key, d in setup.space.items():
        values[key] = (
            d.fixed if d.fixed is not None else trial.suggest_float(key, d.low, d.high, log=d.log)
        )
    return trial, values


def _tell(study, setup: Setup, trial, fig: dict):
    """Record a trial's figures and constraints, then tell Optuna (a run that failed other
    than by a trip makes the trial FAIL, with its reason)."""
    import optuna

    for key in ("runs", "trips", "failed"):
        trial.set_user_attr(key, fig[key])
    if fig["failed"]:
        trial.set_user_attr("error", fig["failed"][0])
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
        return
    # Optuna's constraints (feasible when every one is <= 0): the trips, the worst e_theta
    # above its bound, and the current noise above its bound where there is one
    trial.set_constraint("trips", float(fig["trips"]))
    trial.set_constraint("e_theta_over_bound_rad", _over(fig["e_theta"], setup.e_theta_limit))
    if setup.e_iq_bound() is not None:
        trial.set_constraint("e_iq_over_bound_A", _over(fig["e_iq"], setup.e_iq_bound()))
    if setup.min_phase_margin is not None:  # the worst margin below the bound
        trial.set_constraint(
            "phase_margin_under_bound_deg", _over(-fig["pm"], -setup.min_phase_margin)
        )
        trial.set_user_attr("worst_phase_margin_deg", None if math.isinf(fig["pm"]) else fig["pm"])
    for key in ("e_theta", "e_iq", "bus"):
        trial.set_user_attr(f"worst_{key}", None if math.isinf(fig[key]) else fig[key])
    values = [fig["e_theta"], fig["e_iq"]] if setup.objective == "both" else [fig["e_theta"]]
    study.tell(trial, values)


def _over(value: float, bound: float) -> float:
    """How far ``value`` is above ``bound`` (a finite number Optuna stores: 1e9 for inf)."""
    return 1e9 if math.isinf(value) else value - bound


def _counted(study) -> int:
    """Trials that count towards the total: complete, or failed with a run's reason."""
    import optuna

    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL)
    return sum(
        1
        for t in study.get_trials(deepcopy=False)
        if t.state in states and not t.user_attrs.get("interrupted")
    )


def _requeue_interrupted(study):
    """Trials an interruption left RUNNING: failed as interrupted, their values asked
    again first (``--resume``)."""
    import optuna

    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        optuna.trial.Trial(study, t._trial_id).set_user_attr("interrupted", True)
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)
        study.enqueue_trial(t.params)


def tune(setup: Setup, resume: bool = False) -> dict:
    """Run the study to ``setup.trials`` counted trials and write its outputs; returns
    :func:`~.tunereport.write_outputs`'s summary."""
    with cluster(setup.study.workers, setup.study.scheduler) as client:  # reached first
        study = _made(setup, resume)
        if resume:
            _requeue_interrupted(study)
        done = _counted(study)
        if resume and done >= setup.trials:
            print(
                f"stepper tune: note: the study has {done} trials already, --trials "
                f"{setup.trials}: no trial ran; the outputs are written again from the study",
                flush=True,
            )
        bar = Progress(setup.trials, unit="trials", rate="trials/s", desc="stepper tune: ")
        pending: dict = {}
        try:
            if "reference" not in study.user_attrs:  # the set's own values on every plant
                study.set_user_attr("reference", _evaluate(client, setup, [{}])[0])
            setup.e_theta_limit, why = e_theta_bound(setup, reference(study))
            study.set_user_attr("e_theta_bound", [setup.e_theta_limit, why])
            _run_trials(client, study, setup, bar, pending)
        finally:
            bar.close()
            _interrupted(study, pending)
    return write_outputs(study, setup, reference(study))


def _made(setup: Setup, resume: bool):
    """The output folder and the study (:func:`_open`); a refused storage leaves no folder
    it made behind."""
    out = Path(setup.study.out)
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        return _open(setup, resume)
    except ConfigError:
        if made and not any(out.iterdir()):
            out.rmdir()
        raise


def _run_trials(client, study, setup: Setup, bar, pending: dict):
    """Ask, run and tell trials until ``setup.trials`` are counted.

    Every plant of a trial is a Dask task of its own, the older trials' first. At most one
    trial is in flight on one worker thread (the repeatable order), else one more than the
    threads, so that a freed worker finds a run waiting while the main process tells a
    trial and asks the next. ``pending``: the trials asked and not yet told, by number
    (what an interruption leaves)."""
    from distributed import as_completed

    n = slots(client)
    ahead = 1 if n == 1 else n + 1
    done = _counted(study)
    bar.update_to(done, _progress_note(study))
    running, jobs, runs = as_completed(), {}, {}

    def ask_more():
        while len(pending) < ahead and done + len(pending) < setup.trials:
            with _signals_deferred():  # asked and pending at once, or neither
                trial, values = _ask(study, setup)
                pending[trial.number], runs[trial.number] = (trial, values), {}
            for p, ov in setup.plants.items():
                name = f"{trial.number}|{p}"
                job = make_job(name, setup.study, setup.config, None, {**ov, **values})
                if setup.min_phase_margin is None:
                    f = client.submit(run_batch, [job], True, pure=False, priority=-trial.number)
                else:
                    f = client.submit(run_with_margin, job, pure=False, priority=-trial.number)
                jobs[f.key] = job
                running.add(f)

    ask_more()
    for f in running:
        job = jobs.pop(f.key)
        ((name, r),) = outcome(f, [job], True)
        number, _, plant = name.partition("|")
        got = runs[int(number)]
        got[plant] = r
        if len(got) == len(setup.plants):
            with _signals_deferred():  # told and no longer pending at once, or neither
                trial, _ = pending[int(number)]
                _tell(study, setup, trial, _figures({p: got[p] for p in setup.plants}))
                del pending[int(number)], runs[int(number)]
            done += 1
            bar.update_to(done, _progress_note(study))
            ask_more()


@contextlib.contextmanager
def _signals_deferred():
    """SIGINT, SIGTERM and SIGHUP held back over the block and delivered at its end: a
    trial asked of Optuna is in ``pending`` before an interruption can come (else it
    would stay RUNNING, unmarked), and a trial told leaves it. Only in the main thread,
    where Python's handlers run."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list = []
    kinds = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    old = {s: signal.signal(s, lambda signum, _f: got.append(signum)) for s in kinds}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if got:  # as it would have come: its handler, or its default action
            handler = old[got[0]]
            if callable(handler):
                handler(got[0], None)
            elif handler != signal.SIG_IGN:
                signal.raise_signal(got[0])


def _interrupted(study, pending: dict):
    """Trials asked but not told when the study stopped early: FAIL, marked interrupted,
    and their values queued, so that ``--resume`` asks them again first."""
    import optuna

    for trial, _ in pending.values():
        trial.set_user_attr("interrupted", True)
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
        study.enqueue_trial(trial.params)


def _progress_note(study) -> str:
    ok = feasible(study)
    done = [t for t in study.get_trials(deepcopy=False) if t.values is not None]
    if not done:
        return ""
    text = f"{len(ok)}/{len(done)} feasible"
    if ok:
        best = min(ok, key=lambda t: t.values[0])
        text += f", best e_theta {best.values[0]:.3e} rad"
        if len(best.values) > 1:
            text += f" (e_iq {best.values[1]:.3g} A)"
    return text


def setup_from(
    study: StudySpec,
    config,
    trials,
    space=None,
    envelope=None,
    storage=None,
    seed=None,
    objective="both",
    max_e_iq=None,
    max_e_theta=None,
    min_phase_margin=None,
) -> Setup:
    """The :class:`Setup` of ``stepper tune``'s arguments, every input checked: a bad space
    file or envelope raises :class:`ConfigError` before anything runs."""
    config = Path(config)
    params = load_run(config, study.motor)
    space_dims = load_space(space, params) if space else default_space(params)
    if not any(d.fixed is None for d in space_dims.values()):
        raise ConfigError("the search space has no free parameter (every one is fixed)")
    plants = _plants(study, config, envelope)
    if not plants:
        raise ConfigError(f"{envelope}: the envelope has no plant")
    storage = storage or f"sqlite:///{Path(study.out).resolve() / STUDY_DB}"
    return Setup(
        study,
        config,
        params,
        space_dims,
        plants,
        trials,
        objective,
        max_e_iq,
        seed,
        storage,
        max_e_theta,
        min_phase_margin,
    )
