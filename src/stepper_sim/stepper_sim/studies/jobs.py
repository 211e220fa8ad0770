"""Runs of many configurations: on a Dask cluster in engine mode, one by one in the graph modes.

A study (``compare``, ``sweep``, ``robustness``) is a list of jobs. They run in
Dask worker processes on a ``LocalCluster`` of this machine's cores by default,
or on an existing cluster given by its scheduler address (``tcp://HOST:PORT``;
the workers need this package installed and the same paths to the parameter
files and bag folders). A Dask task is a batch of consecutive jobs
(:func:`run_batch`, :func:`batch_size`, smaller as the jobs run out), so that
the scheduler's round trip and the task's transfer are paid once a batch, not
once a run; at most
:data:`IN_FLIGHT` batches a worker are submitted at a time, so that the client's
memory does not grow with the study. A job that trips or fails is recorded with
its error and the rest go on. Each result is appended to ``points.jsonl`` in
the output folder as it arrives, so that ``resume`` can skip the jobs already
done; what the client keeps of each can be cut down (``keep``) while the file
keeps all of it.

dask.distributed is imported when a study starts, not before.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from pathlib import Path

from ..errors import ConfigError, RunError
from ..graph.modes import execute
from ..specs import RunSpec, StudySpec
from .progress import Progress

__all__ = [
    "make_job",
    "job_spec",
    "run_one",
    "run_batch",
    "batch_size",
    "Tally",
    "run_jobs",
    "POINTS",
]

POINTS = "points.jsonl"
"""The file of a study's output folder that holds one finished job per line."""

MAX_BATCH = 32
"""The most jobs in one Dask task: about 10 s of a worker's time for runs of 36 s, so
that the progress line still moves every few seconds."""

IN_FLIGHT = 2
"""Batches submitted ahead per worker: one running, one waiting."""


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


def run_batch(jobs, keep_going: bool = False) -> list:
    """The jobs of one Dask task, one after the other in this process: ``[(name, figures),
    ...]`` in their order. Each is :func:`run_one`, so a batch gives the same numbers, bit
    for bit, as the runs one by one: every run builds its blocks and states from its own
    parameters, and only the compiled code is shared."""
    return [run_one(job, keep_going) for job in jobs]


def batch_size(jobs: int, slots: int) -> int:
    """Jobs in the next Dask task when ``jobs`` are left for ``slots`` worker threads: a
    quarter of a slot's share, at most :data:`MAX_BATCH`, at least 1 -- batches that shrink
    as the study nears its end, so that no worker waits long for the last one."""
    return max(1, min(MAX_BATCH, jobs // (4 * max(1, slots))))


def _done_before(out: Path, jobs, keep=None) -> dict:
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
            done[job[0]] = keep(rec["result"]) if keep is not None else rec["result"]
    return done


class Tally:
    """The progress line of a study, over one call of :func:`run_jobs` or several (the
    rounds of a bisection): the points done, and among them those that tripped (an
    outcome a study looks for, not a failure) and those that failed.

    ``total``: the points to run, or an upper bound of them (then ``desc`` says so)."""

    def __init__(self, total: int, desc: str = ""):
        self.bar = Progress(total, unit="points", rate="points/s", desc=desc)
        self.done = self.tripped = self.failed = 0

    def add(self, r: dict):
        """One point's figures (an ``"error"`` with ``"trip"``: the drive tripped)."""
        self.done += 1
        if "error" in r:
            if r.get("trip"):
                self.tripped += 1
            else:
                self.failed += 1
        self.bar.update_to(self.done, self.note())

    def note(self) -> str:
        parts = [f"{self.tripped} tripped"] * bool(self.tripped)
        return ", ".join(parts + [f"{self.failed} failed"] * bool(self.failed))

    def close(self):
        self.bar.close()


def run_jobs(
    jobs, study: StudySpec, keep_going: bool = False, desc: str = "", keep=None, tally=None
):
    """``{name: figures}`` of every job (see :func:`run_one` for ``keep_going``).

    Engine mode runs on Dask: a ``LocalCluster`` of ``study.workers`` processes (None:
    every core), or the cluster of ``study.scheduler``, in batches (:func:`run_batch`).
    The graph modes run here, one job at a time (each is a DDS graph of its own). Each
    result is appended to ``study.out/points.jsonl`` as it comes, and ``study.resume``
    takes the results already there for the same jobs instead of running them again. A
    progress line counts the jobs (``tally``: a :class:`Tally` of several calls, else one
    of this call's jobs). ``keep(figures)``, if given, is what is kept and
    returned of each result (the file has all of it): a study of many plants then holds
    a few numbers a plant, not its figures.
    """
    out, resume = study.out, study.resume
    done = _done_before(out, jobs, keep) if (out is not None and resume) else {}
    todo = [j for j in jobs if j[0] not in done]
    log = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        log = open(out / POINTS, "a" if resume else "w")
    results = dict(done)
    own = tally is None
    if own:
        tally = Tally(len(jobs), desc)
    for r in done.values():
        tally.add(r)

    def record(job, name, r):
        if log is not None:
            log.write(json.dumps({"name": name, "job": job, "result": r}) + "\n")
            log.flush()
        results[name] = keep(r) if keep is not None else r
        tally.add(r)

    try:
        if study.mode != "engine" or not todo:
            for job in todo:
                record(job, *run_one(job, keep_going))
        else:
            _on_dask(todo, study.workers, study.scheduler, keep_going, record)
    finally:
        if own:
            tally.close()
        if log is not None:
            log.close()
    return {j[0]: results[j[0]] for j in jobs}


MALLOC = (("MALLOC_MMAP_THRESHOLD_", 32 << 20), ("MALLOC_TRIM_THRESHOLD_", 64 << 20))
"""glibc's allocator settings of the local cluster's workers [bytes], read when a process
starts: arrays up to 32 MiB from the heap, and the heap handed back to the system beyond
64 MiB free (glibc's own ceiling and its rule of twice it). Dask's default, a trim
threshold of 64 KiB, hands each run's freed arrays back and faults them in again at the
next run: about 2,000 page faults a plant, 5 ms of system time on this machine
(docs/performance.md)."""

LOCAL_CONFIG = {
    **{f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in MALLOC},
    "distributed.worker.profile.enabled": False,
}
"""The Dask settings of the local cluster: :data:`MALLOC`, and no statistical profiler in
the workers. Its samples of the task's stack, every 10 ms, are for a dashboard the local
cluster does not serve, and cost 2-3 ms of a worker's time a plant (docs/performance.md)."""


def _on_dask(jobs, workers, scheduler, keep_going, record):
    with cluster(workers, scheduler) as client:
        run_on(client, jobs, keep_going, record)


@contextlib.contextmanager
def cluster(workers=None, scheduler=None):
    """A Dask client: of the cluster at ``scheduler``, else of a ``LocalCluster`` of
    ``workers`` single-threaded processes (None: every core) started with the settings
    :data:`LOCAL_CONFIG`; closed on leaving."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client, local = Client(scheduler, timeout="20s"), None
        except OSError as exc:  # distributed's timeout is an OSError: not a write
            raise ConfigError(
                f"--scheduler {scheduler}: cannot connect ({' '.join(str(exc).split())}); "
                "is a dask scheduler running there?"
            ) from None
    else:
        import dask

        with dask.config.set(LOCAL_CONFIG):
            local = LocalCluster(
                n_workers=workers or os.cpu_count() or 1,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
        client = Client(local)
    try:
        yield client
    finally:
        client.close()
        if local is not None:
            local.close()


def slots(client) -> int:
    """The worker threads of ``client``'s cluster (at least 1)."""
    return max(1, sum(client.nthreads().values()))


def run_on(client, jobs, keep_going, record, batch=None):
    """Run ``jobs`` on ``client``'s cluster in :func:`run_batch` tasks, :data:`IN_FLIGHT`
    per worker thread; ``record(job, name, figures)`` for each, as they finish.
    ``batch(left, slots)``: the jobs of the next task (default :func:`batch_size`)."""
    from distributed import as_completed

    n = slots(client)
    size = batch or batch_size
    todo = list(reversed(jobs))  # popped from the end: in their order
    by_key = {}

    def submit():  # guided: the batches shrink as the jobs run out, so the last balance
        if not todo:
            return None
        chunk = [todo.pop() for _ in range(min(len(todo), size(len(todo), n)))]
        f = client.submit(run_batch, chunk, keep_going, pure=False)
        by_key[f.key] = chunk
        return f

    running = as_completed([f for f in (submit() for _ in range(IN_FLIGHT * n)) if f])
    for f in running:
        chunk = by_key.pop(f.key)
        for job, (name, r) in zip(chunk, outcome(f, chunk, keep_going)):
            record(job, name, r)
        nxt = submit()
        if nxt is not None:
            running.add(nxt)


def outcome(future, chunk, keep_going: bool) -> list:
    """The ``[(name, figures), ...]`` of a finished :func:`run_batch` task of the jobs
    ``chunk``; released. With ``keep_going`` a worker that itself failed (its process
    died) gives each job that error, as :func:`run_one` gives a failed run's."""
    if future.status == "error" and keep_going:
        exc = future.exception()
        text = " ".join(str(exc).split()) or type(exc).__name__
        done = [(job[0], {"set": job[0], "error": text}) for job in chunk]
    else:
        done = future.result()
    future.release()
    return done
