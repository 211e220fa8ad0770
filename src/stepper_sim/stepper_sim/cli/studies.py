"""The studies' commands: ``stepper plant check``, ``compare``, ``robustness``, ``tune``
and ``sweep``: their parsers and what each hands to :mod:`stepper_sim.studies`."""

from __future__ import annotations

from pathlib import Path

from stepper_interfaces import contract as c

from ..errors import writing
from ..graph import MODES
from ..specs import StudySpec
from .args import UsageError, add_cluster_args, add_run_args, count, positives, seed

__all__ = [
    "add_plant",
    "plant_check",
    "study_spec",
    "add_compare",
    "compare_sets",
    "add_robustness",
    "robustness_study",
    "add_tune",
    "tune_study",
    "add_sweep",
    "sweep_grid",
]


def add_plant(sub):
    """The parser of ``stepper plant`` and its ``check``."""
    pl = sub.add_parser("plant", help="plant parameter files")
    psub = pl.add_subparsers(dest="plant_command", required=True)
    chk = psub.add_parser(
        "check", help="validate a motor file and print what its values imply, with warnings"
    )
    chk.add_argument("--motor", required=True, help="the plant parameter file to check")
    chk.add_argument(
        "--config",
        help="a controller set: also its speed loop against its filter, and the reference's "
        "peak speed and current against the drive",
    )
    chk.add_argument(
        "--rated-current",
        type=float,
        metavar="A",
        help="the datasheet's rated phase current [A] (default: trip_current_A / 2, said so)",
    )
    chk.set_defaults(func=plant_check)


def plant_check(a) -> int:
    """``stepper plant check``: the figures a motor file implies, and its warnings."""
    from ..config import load_param_file, load_run
    from ..studies.plantcheck import MOTOR_CONSTANTS, check_plant, format_check, given_values

    plant = load_param_file(a.motor, (c.PLANT,)).get(c.PLANT)
    if plant is None:
        raise UsageError(f"{a.motor}: no section for {c.PLANT}")
    given = given_values(a.motor)
    missing = [k for k in MOTOR_CONSTANTS if k not in given]
    if missing:
        raise UsageError(
            f"{a.motor}: the motor's own constants are missing ({', '.join(missing)}): a motor "
            "file gives them from its datasheet (docs/howto/your-motor.md)"
        )
    ctrl = load_run(a.config, a.motor) if a.config else None
    if a.rated_current is not None:
        if not 0.0 < a.rated_current <= plant["trip_current_A"] * 10:
            raise UsageError(
                f"--rated-current {a.rated_current:g}: must be in (0, 10 x trip_current_A = "
                f"{plant['trip_current_A'] * 10:g}] A"
            )
        rated, note = a.rated_current, f"rated current {a.rated_current:g} A, --rated-current"
    else:
        rated = plant["trip_current_A"] / 2.0
        note = f"rated current {rated:g} A = trip_current_A / 2; give --rated-current"
    rows, warnings = check_plant(plant, rated, ctrl)
    print(format_check(rows, warnings, a.motor, note + (f"; set {a.config}" if a.config else "")))
    defaults = sorted(set(plant) - given)
    if defaults:
        print(
            f"from the default plant (not in {a.motor}): {len(defaults)} values, "
            + ", ".join(defaults)
        )
    return 0


def study_spec(a) -> StudySpec:
    """The :class:`~stepper_sim.specs.StudySpec` of a study's arguments."""
    return StudySpec(
        Path(a.out),
        a.motor,
        a.duration,
        getattr(a, "mode", "engine"),
        workers=a.jobs,
        scheduler=a.scheduler,
        resume=getattr(a, "resume", False),
    )


def add_compare(sub):
    """The parser of ``stepper compare``."""
    cp = sub.add_parser(
        "compare", help="the paper's sets for 36 s each: Tables II and III, report.md"
    )
    cp.add_argument("--out", default="out/compare", help="report folder (default %(default)s)")
    cp.add_argument(
        "--mode",
        choices=MODES,
        default="engine",
        help="mode of every run (default %(default)s; the graph modes run one set at a time)",
    )
    add_cluster_args(cp)
    cp.add_argument(
        "--bags",
        action="store_true",
        help="record a bag per set under OUT/bags (engine mode records none by default: "
        "the compiled kernel then runs each set in well under a second)",
    )
    add_run_args(cp)
    cp.set_defaults(func=compare_sets)


def compare_sets(a) -> int:
    """``stepper compare``: the paper's sets, Tables II and III."""
    from ..studies.compare import compare

    with writing("the study's outputs", a.out):
        compare(study_spec(a), bags=a.bags)
    return 0


def add_robustness(sub):
    """The parser of ``stepper robustness``."""
    rb = sub.add_parser(
        "robustness",
        help="controller sets on perturbed plants (+/-30 %% cases or drawn variants), "
        "controllers unchanged",
    )
    rb.add_argument(
        "--out", help="report folder (default out/robustness, with --boundary out/envelope)"
    )
    rb.add_argument(
        "--filter-map",
        action="store_true",
        help="map every set over load-mass factors 0.25-2 and speed-filter cut-offs 20-160 Hz "
        "(trip, RMS e_theta, RMS e_iq), and choose the cut-off of the widest passing load "
        "range: OUT/filter_map.md|csv|json|png",
    )
    rb.add_argument(
        "--loads",
        type=positives,
        metavar="F1,F2,...",
        help="with --filter-map: the load-mass factors of the map, 1 among them (default "
        "0.25,0.35,0.5,0.7,1,1.4,2)",
    )
    rb.add_argument(
        "--cutoffs",
        type=positives,
        metavar="HZ1,HZ2,...",
        help="with --filter-map: the speed filter's cut-offs [Hz] (default "
        "20,25,30,35,40,50,60,80,100,120,160)",
    )
    rb.add_argument(
        "--boundary",
        action="store_true",
        help="find, for every set and uncertain plant parameter, the factors below and above "
        "nominal where the set first trips and where its RMS first exceeds 2x nominal "
        "(bisection on a log scale in [0.1, 10] to 2 %%): OUT/envelope.md|csv|json|png",
    )
    rb.add_argument(
        "--variants",
        metavar="FILE.yaml",
        help="draw the plants from the distributions of FILE (e.g. "
        "config/robustness/uniform_30.yaml) instead of the 23 default cases",
    )
    rb.add_argument("--samples", type=count, help="plants to draw (default: the variants file's)")
    rb.add_argument("--seed", type=seed, help="seed of the draw (default: the variants file's)")
    rb.add_argument(
        "--config",
        action="append",
        metavar="SET.yaml",
        help="controller set to study, repeatable (default: the paper's sets and the PI baseline)",
    )
    add_cluster_args(rb)
    rb.add_argument(
        "--resume", action="store_true", help="skip the cases already in OUT/points.jsonl"
    )
    add_run_args(rb)
    rb.set_defaults(func=robustness_study)


def robustness_study(a) -> int:
    """``stepper robustness``: controller sets on perturbed plants; 1 if a case failed."""
    if a.variants is None and (a.samples is not None or a.seed is not None):
        raise UsageError("--samples and --seed need --variants (the default cases are fixed)")
    if a.filter_map and (a.variants is not None or a.boundary):
        raise UsageError("--filter-map runs its own grid: no --variants, no --boundary")
    if not a.filter_map and (a.loads or a.cutoffs):
        raise UsageError("--loads and --cutoffs set the grid of --filter-map")
    if a.loads and 1.0 not in a.loads:
        raise UsageError(
            f"--loads {','.join(f'{x:g}' for x in a.loads)}: the map needs the nominal load, 1"
        )
    if a.boundary and a.variants is not None:
        raise UsageError("--boundary searches each parameter alone: no --variants")
    kind = "filter_map" if a.filter_map else "envelope" if a.boundary else "robustness"
    a.out = a.out or f"out/{kind}"
    with writing("the study's outputs", a.out):
        if a.filter_map:
            from ..studies.filtermap import filter_map

            grid = {"loads": a.loads, "cutoffs": a.cutoffs}
            filter_map(study_spec(a), configs=a.config, **{k: v for k, v in grid.items() if v})
            return 0
        if a.boundary:
            from ..studies.envelope import envelope

            envelope(study_spec(a), configs=a.config)
            return 0
        from ..studies.plants import Variants
        from ..studies.robustness import robustness

        variants = Variants(a.variants, a.samples, a.seed) if a.variants else None
        doc = robustness(study_spec(a), configs=a.config, variants=variants)
    return 0 if doc["passed"] else 1


def add_tune(sub):
    """The parser of ``stepper tune``."""
    tu = sub.add_parser(
        "tune",
        help="search a set's gains for ones that hold over an envelope of plants (Optuna, "
        "on Dask; the study kept in a database)",
    )
    tu.add_argument("--config", required=True, help="the controller set whose gains to tune")
    tu.add_argument(
        "--trials", type=count, default=200, help="trials in all (default %(default)s)"
    )
    tu.add_argument("--out", default=None, help="output folder (default out/tune_<set>)")
    tu.add_argument(
        "--space",
        metavar="SPACE.yaml",
        help="change the search space: node.param: [low, high] narrows or adds a range, "
        "node.param: value fixes it (default: the set's gains, learning rates, beta and the "
        "filter's cut-off, each its value /10 to x10 within its spec)",
    )
    tu.add_argument(
        "--envelope",
        metavar="VARIANTS.yaml",
        help="the plants, a variants file as stepper robustness takes (default: nominal, the "
        "8 corners of +/-30 %% on R, K_m and the load masses, and the load masses x0.5, x2)",
    )
    tu.add_argument(
        "--storage",
        help="the study's database, any SQLAlchemy URL Optuna takes (default "
        "sqlite:///OUT/study.db)",
    )
    tu.add_argument(
        "--objective",
        choices=("both", "theta"),
        default="both",
        help="both: the worst RMS of e_theta and of e_iq, minimised together (a Pareto "
        "front); theta: e_theta alone, e_iq bounded by --max-e-iq (default %(default)s)",
    )
    tu.add_argument(
        "--max-e-iq",
        type=float,
        default=None,
        metavar="A",
        help="a bound on the worst RMS of e_iq [A], a constraint of every trial (default: "
        "none with --objective both, 0.5 with --objective theta)",
    )
    tu.add_argument(
        "--max-e-theta",
        type=float,
        default=None,
        metavar="RAD",
        help="a bound on the worst RMS of e_theta [rad] over the envelope, a constraint of "
        "every trial (default: 10 x the set's own RMS e_theta on the nominal plant, or 5 %% "
        "of the reference's amplitude where the set's own values do not run there)",
    )
    tu.add_argument(
        "--min-phase-margin",
        type=float,
        default=None,
        metavar="DEG",
        help="a floor on the smallest phase margin of the set's loops, linearised on each "
        "plant of the envelope (stepper loops), a constraint of every trial (default: none)",
    )
    tu.add_argument("--resume", action="store_true", help="go on with the study in --storage")
    tu.add_argument(
        "--seed", type=seed, help="seed of the sampler (default: none, not repeatable)"
    )
    add_cluster_args(tu)
    add_run_args(tu)
    tu.set_defaults(func=tune_study)


def tune_study(a) -> int:
    """``stepper tune``: the study, ``OUT/tuned.yaml`` and its report."""
    from ..studies.tune import setup_from, tune

    if a.max_e_iq is not None and not 0.0 < a.max_e_iq < 1e3:
        raise UsageError(f"--max-e-iq {a.max_e_iq:g}: must be a current in (0, 1000) A")
    if a.max_e_theta is not None and not 0.0 < a.max_e_theta < 1e3:
        raise UsageError(f"--max-e-theta {a.max_e_theta:g}: must be an angle in (0, 1000) rad")
    if a.min_phase_margin is not None and not 0.0 < a.min_phase_margin < 90.0:
        raise UsageError(f"--min-phase-margin {a.min_phase_margin:g}: must be in (0, 90) deg")
    a.out = a.out or f"out/tune_{Path(a.config).stem}"
    setup = setup_from(
        study_spec(a),
        a.config,
        a.trials,
        a.space,
        a.envelope,
        a.storage,
        a.seed,
        a.objective,
        a.max_e_iq,
        a.max_e_theta,
        a.min_phase_margin,
    )
    with writing("the study's outputs", a.out):
        summary = tune(setup, resume=a.resume)
    values = ", ".join(f"{v:.4g}" for v in summary["values"])
    print(f"chosen: trial {summary['trial']} ({values}); files: {', '.join(summary['files'])}")
    return 0


def add_sweep(sub):
    """The parser of ``stepper sweep``."""
    sw = sub.add_parser(
        "sweep", help="a grid of parameter values in engine mode, on a Dask cluster"
    )
    sw.add_argument("--config", required=True, help="the controller set every point starts from")
    sw.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.PARAM=V1,V2,...",
        help="a parameter and its values (YAML), repeatable: the grid is every combination; "
        "NODE.A+NODE.B=V1,V2,... gives both parameters each value together",
    )
    sw.add_argument(
        "--out", default="out/sweep", help="folder of the results and bags (default %(default)s)"
    )
    sw.add_argument(
        "--no-bag", action="store_true", help="record no bag (default: OUT/pointNNN per point)"
    )
    add_cluster_args(sw)
    sw.add_argument(
        "--resume", action="store_true", help="skip the points already in OUT/points.jsonl"
    )
    add_run_args(sw)
    sw.set_defaults(func=sweep_grid)


def sweep_grid(a) -> int:
    """``stepper sweep``: a grid of parameter values; 1 if a point failed."""
    from ..studies.sweep import sweep

    with writing("the study's outputs", a.out):
        res = sweep(study_spec(a), a.config, a.set, bags=not a.no_bag)
    return 1 if any("error" in r for r in res.values()) else 0
