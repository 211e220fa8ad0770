#!/usr/bin/env python3
"""Benchmark (not part of CI): the mutation score of the physics, the filter, the reference,
the laws and the analysis, with cosmic-ray over the fast tests, in plain Python.

Each module is mutated in a copy of the tree (never in this one), and each mutant runs the
tests that cover the module with NUMBA_DISABLE_JIT=1 (one implementation of each block: the
plain-Python run is the compiled code's source). Prints, per module, the mutants killed and
survived and the score killed / (killed + survived), and writes each survivor's diff to
OUT/survivors-MODULE.txt.

With ``--sample N`` each module runs N of its mutants drawn at random (seeded), the
others marked skipped: the score is then an estimate, printed with its 95 % interval
(Wilson). The plant alone has about 2900 mutants, and its tests take 3 to 13 s each in plain
Python. The session of each module is kept in OUT/session-MODULE.sqlite; ``--resume`` runs only
its mutants not yet run (the tree must not have changed in between), and with
``--rerun-survivors`` its survivors again, after tests were added.

Needs cosmic-ray (`.venv/bin/pip install -r requirements-mutation.txt`). Usage:
mutation_score.py [MODULE ...] [--out DIR] [--jobs N] [--sample N [--seed S]] [--resume]
(default: every module below, every mutant, 2 jobs)
"""

import argparse
import json
import math
import os
import random
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = Path(sys.executable)
L = "tests/test_learning.py"
TARGETS = {
    "plant": (
        "src/stepper_sim/stepper_sim/model/plant.py",
        "tests/test_plant.py tests/test_contract_and_params.py",
    ),
    **{
        part: (
            f"src/stepper_sim/stepper_sim/model/{part}.py",
            "tests/test_plant.py tests/test_bench_effects.py",
        )
        for part in ("motor", "mechanics", "drive", "sensors", "thermal", "integration")
    },
    "kalman": ("src/stepper_control/stepper_control/kalman.py", "tests/test_speed_filter.py"),
    "reference": (
        "src/stepper_control/stepper_control/reference.py",
        "tests/test_equations.py -k reference",
    ),
    "learning": ("src/stepper_control/stepper_control/learning.py", L),
    "controllers": (
        "src/stepper_control/stepper_control/controllers.py",
        f"tests/test_equations.py tests/test_contract_and_params.py {L} -k 'not bag'",
    ),
    "laws.pi": (
        "src/stepper_control/stepper_control/laws/pi.py",
        "tests/test_equations.py -k 'not bag'",
    ),
    "laws.adaptive": (
        "src/stepper_control/stepper_control/laws/adaptive.py",
        f"{L}::test_the_adaptive_laws_step_14_and_15_inside_their_balls "
        f"{L}::test_the_learning_laws_defaults_and_their_positive_gains {L}",
    ),
    "laws.pade": (
        "src/stepper_control/stepper_control/laws/pade.py",
        f"{L}::test_the_pade_laws_solve_their_algebraic_loop_and_step_their_state {L}",
    ),
    "laws.delay_line": (
        "src/stepper_control/stepper_control/laws/delay_line.py",
        f"{L}::test_the_delay_line_laws_12_and_13_over_three_periods {L}",
    ),
    "metrics": (
        "src/stepper_sim/stepper_sim/analysis/metrics.py",
        "tests/test_equations.py tests/test_studies.py -k 'rms or periodic or figures or period "
        "or window'",
    ),
}
"""Module name -> (its file, the tests that cover it)."""


def sample(session: Path, n: int, seed: int):
    """Mark all but ``n`` mutants of ``session`` (drawn with ``seed``) skipped."""
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    with use_db(str(session)) as db:
        ids = sorted(w.job_id for w in db.work_items)
        keep = set(random.Random(seed).sample(ids, min(n, len(ids))))
        skip = WorkResult(worker_outcome=WorkerOutcome.SKIPPED, output="not in the sample")
        db.set_multiple_results([i for i in ids if i not in keep], skip)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % interval of a proportion k / n (Wilson score interval)."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    mid = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return mid - half, mid + half


def score(
    name: str, out: Path, n_sample=None, seed=0, resume=False, rerun_survivors=False
) -> dict:
    path, tests = TARGETS[name]
    with tempfile.TemporaryDirectory(prefix=f"mutation-{name}-") as d:
        tree = Path(d)
        for part in ("src", "tests", "config", "pytest.ini"):
            src = ROOT / part
            (shutil.copytree if src.is_dir() else shutil.copy)(src, tree / part)
        pkgs = ":".join(
            str(tree / "src" / p) for p in ("stepper_interfaces", "stepper_control", "stepper_sim")
        )
        cmd = (
            f"env NUMBA_DISABLE_JIT=1 PYTHONPATH={pkgs} {PY} -m pytest -x -q "
            f"-p no:cacheprovider {tests}"
        )
        (tree / "cr.toml").write_text(
            "[cosmic-ray]\n"
            f'module-path = "{path}"\n'
            "timeout = 1800.0\n"
            "excluded-modules = []\n"
            f"test-command = {json.dumps(cmd)}\n"
            '[cosmic-ray.distributor]\nname = "local"\n'
        )
        cr = PY.parent / "cosmic-ray"
        run = lambda *a: subprocess.run(  # noqa: E731
            [str(cr), *a], cwd=tree, capture_output=True, text=True, check=True
        )
        session = (out / f"session-{name}.sqlite").resolve()
        if resume and session.exists() and rerun_survivors:
            import sqlite3

            with sqlite3.connect(session) as db:  # their results go: cosmic-ray runs them again
                db.execute("DELETE FROM work_results WHERE test_outcome = 'SURVIVED'")
        if not (resume and session.exists()):
            session.unlink(missing_ok=True)
            run("init", "cr.toml", str(session))
            if n_sample:
                sample(session, n_sample, seed)
        run("exec", "cr.toml", str(session))
        dump = run("dump", str(session)).stdout
    killed, survived, skipped, diffs = 0, 0, 0, []
    for line in dump.splitlines():
        item, result = json.loads(line)
        outcome = (result or {}).get("test_outcome")
        skipped += (result or {}).get("worker_outcome") == "skipped"
        if outcome == "killed":
            killed += 1
        elif outcome == "survived":
            survived += 1
            diffs.append(result.get("diff") or json.dumps(item))
    (out / f"survivors-{name}.txt").write_text("\n\n".join(diffs) + "\n")
    total = killed + survived
    return {
        "module": name,
        "killed": killed,
        "survived": survived,
        "score": killed / total if total else float("nan"),
        "interval": wilson(killed, total) if skipped else None,  # a sample: an estimate
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("modules", nargs="*", default=list(TARGETS), choices=list(TARGETS))
    ap.add_argument("--out", default="out/mutation", help="folder of the survivors' diffs")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="modules at once")
    ap.add_argument("--sample", type=int, help="mutants per module, drawn at random")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sample")
    ap.add_argument("--resume", action="store_true", help="keep the mutants already run")
    ap.add_argument(
        "--rerun-survivors",
        action="store_true",
        help="with --resume: run the survivors again (after tests were added; a killed "
        "mutant stays killed)",
    )
    a = ap.parse_args()
    if not (PY.parent / "cosmic-ray").exists():
        sys.exit("cosmic-ray is not installed: .venv/bin/pip install -r requirements-mutation.txt")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(a.jobs) as ex:
        rows = list(
            ex.map(
                lambda m: score(m, out, a.sample, a.seed, a.resume, a.rerun_survivors), a.modules
            )
        )
    print(f"{'module':18s} {'killed':>7s} {'survived':>9s} {'score':>7s}")
    for r in rows:
        ci = r["interval"]
        ci = f"  (95 %: {ci[0]:.1%} .. {ci[1]:.1%})" if ci else ""
        print(f"{r['module']:18s} {r['killed']:7d} {r['survived']:9d} {r['score']:7.1%}{ci}")
    k, s = sum(r["killed"] for r in rows), sum(r["survived"] for r in rows)
    print(
        f"{'all':18s} {k:7d} {s:9d} {k / (k + s) if k + s else float('nan'):7.1%}  "
        f"(target 85 %; survivors' diffs in {out})"
    )


if __name__ == "__main__":
    main()
