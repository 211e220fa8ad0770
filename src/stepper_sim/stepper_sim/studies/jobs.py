"""Runs of many configurations: on a Dask cluster in engine mode, one by one in the graph modes.

A study (``compare``, ``sweep``, ``robustness``) is a list of jobs; each job runs
in a Dask worker process (:func:`run_one`) on a ``LocalCluster`` of this
machine's cores by default, or on an existing cluster given by its scheduler
address (``tcp://HOST:PORT``; the workers need this package installed and the
same paths to the parameter files and bag folders). A job that trips or fails
is recorded with its error and the rest go on. Each result is appended to
``points.jsonl`` in the output folder as it arrives, so that ``resume`` can
skip the jobs already done.

dask.distributed is imported when a study starts, not before.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from ..errors import ConfigError, RunError
from ..graph.modes import execute
from ..progress import Progress
from ..specs import RunSpec, StudySpec

__all__ = ["make_job", "job_spec", "run_one", "run_jobs", "POINTS"]

POINTS = "points.jsonl"
"""The file of a study's output folder that holds one finished job per line."""


def make_job(name: str, study: StudySpec, config, bag=None, overrides=None) -> tuple:
    """A job: a name, the parameter files (absolute paths), the mode, the duration [s],
    its bag folder or None, and ``{"node.param": value}`` overrides: plain values, so that
    it travels to a Dask worker and into ``points.jsonl`` as it is."""
    return (
        name,
        str(Path(config).resolve()),
        str(Path(study.motor).resolve()),
        study.mode,
        study.duration_s,
        str(Path(bag).resolve()) if bag is not None else None,
        dict(overrides or {}),
    )


def job_spec(job) -> RunSpec:
    """The :class:`~stepper_sim.specs.RunSpec` of a job (its files read and validated)."""
    _name, config, motor, mode, duration, bag, overrides = job
    return RunSpec(config, motor, duration, mode, bag, overrides)


def run_one(job, keep_going: bool = False):
    """One job: its run and its figures, ``(name, figures)``; runs in a Dask worker.

    With ``keep_going`` a run that fails gives ``{"set": name, "error": message}``
    (``"trip": true`` when the drive tripped) instead of raising.
    """
    name, bag = job[0], job[5]
    try:
        spec = job_spec(job)
        if bag is not None and Path(bag).exists():
            shutil.rmtree(bag)
        summary, r = execute(spec)
    except (RunError, ConfigError, OSError, ValueError, ArithmeticError) as exc:
        if not keep_going:
            raise
        text = " ".join(str(exc).split()) or type(exc).__name__
        return name, {"set": name, "error": text, "trip": "drive trip" in text}
    r["wall_s"] = summary["wall_s"]
    r["set"] = name
    return name, r


def _done_before(out: Path, jobs) -> dict:
    """The results in ``out/points.jsonl`` of jobs that are the same as in ``jobs``."""
    f = out / POINTS
    if not f.exists():
        return {}
    want = {j[0]: j for j in jobs}
    done = {}
    for line in f.read_text().splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue  # a line cut by an interrupted study
        job = want.get(rec.get("name"))
        if job is not None and rec.get("job") == json.loads(json.dumps(job)):
            done[job[0]] = rec["result"]
    return done


def run_jobs(jobs, study: StudySpec, keep_going: bool = False, desc: str = ""):
    """``{name: figures}`` of every job (see :func:`run_one` for ``keep_going``).

    Engine mode runs on Dask: a ``LocalCluster`` of ``study.workers`` processes (None:
    every core), or the cluster of ``study.scheduler``. The graph modes run here, one job
    at a time (each is a DDS graph of its own). Each result is appended to
    ``study.out/points.jsonl`` as it comes, and ``study.resume`` takes the results already
    there for the same jobs instead of running them again. A progress line counts the jobs.
    """
    out, resume = study.out, study.resume
    done = _done_before(out, jobs) if (out is not None and resume) else {}
    todo = [j for j in jobs if j[0] not in done]
    log = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        log = open(out / POINTS, "a" if resume else "w")
    results = dict(done)
    failed = sum(1 for r in done.values() if "error" in r)
    bar = Progress(len(jobs), unit="points", rate="points/s", desc=desc)
    bar.update_to(len(results))

    def record(job, name, r):
        nonlocal failed
        results[name] = r
        failed += "error" in r
        if log is not None:
            log.write(json.dumps({"name": name, "job": job, "result": r}) + "\n")
            log.flush()
        bar.update_to(len(results), f"{failed} failed" if failed else "")

    try:
        if study.mode != "engine" or not todo:
            for job in todo:
                record(job, *run_one(job, keep_going))
        else:
            _on_dask(todo, study.workers, study.scheduler, keep_going, record)
    finally:
        bar.close()
        if log is not None:
            log.close()
    return {j[0]: results[j[0]] for j in jobs}


def _on_dask(jobs, workers, scheduler, keep_going, record):
    import logging

    from distributed import Client, LocalCluster, as_completed

    if scheduler:
        client, cluster = Client(scheduler, timeout="20s"), None
    else:
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        client = Client(cluster)
    try:
        by_key = {}
        futures = []
        for job in jobs:
            f = client.submit(run_one, job, keep_going, pure=False)
            by_key[f.key] = job
            futures.append(f)
        for f in as_completed(futures):
            job = by_key[f.key]
            if f.status == "error" and keep_going:
                exc = f.exception()
                r = {"set": job[0], "error": " ".join(str(exc).split()) or type(exc).__name__}
                record(job, job[0], r)
                continue
            record(job, *f.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
