"""Node processes forked from the launcher, which has loaded what they share once.

A node started as its console script spends CPU on imports before it does
anything: rclpy, and, where its blocks are not compiled ahead of time
(:func:`stepper_control.jit.aot_find`), numba, scipy and the compiled blocks; five
of them on two cores pay that five times before step 0 (docs/performance.md).
In processes mode the launcher therefore imports rclpy, the node modules and
the compiled blocks once, and then forks each node: the child is an OS process
of its own (its own PID, session, log, DDS participant) that runs the node's
``main`` exactly as its console script would, with everything already loaded.

Nothing of DDS exists before the fork: rclpy is imported, never initialised,
in the launcher. A process forks only while no Python thread but its main one
runs and no DDS thread exists (:func:`can_fork`). Fast DDS keeps threads, such
as its shared-memory watchdog (``dds.shm.wdog``), after rclpy shuts down, and a
child forked from such a process hangs in ``rclpy.init``; after a composed run
in the same process, for instance, the launcher starts the console scripts as
before. The only other threads of a launcher are the idle workers of numpy's
and scipy's OpenBLAS, which register fork handlers of their own.

The child closes every inherited file descriptor but its standard streams (as
:mod:`subprocess` does), restores the default signal dispositions and leaves
through ``os._exit``, never back into the launcher's code. :class:`ForkedNode`
has the part of :class:`subprocess.Popen` the launcher uses.
"""

from __future__ import annotations

import ctypes
import io
import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path

__all__ = ["can_fork", "may_fork", "preload", "ForkedNode"]


def can_fork() -> bool:
    """Whether this process may fork its nodes: no Python thread but the main one, and no
    thread of DDS (Fast DDS names them ``dds.*``; Linux: /proc/self/task)."""
    if threading.active_count() != 1:
        return False
    try:
        tasks = Path("/proc/self/task")
        names = [(t / "comm").read_text().strip() for t in tasks.iterdir()]
    except OSError:  # pragma: no cover - not Linux
        return False
    return not any(n.startswith("dds.") for n in names)


def may_fork() -> bool:
    """:func:`can_fork`, with one warning line (once a process) where it refuses."""
    ok = can_fork()
    if not ok:
        from stepper_control.jit import fallback

        fallback(
            "this process has threads besides the main one, so its nodes are started as new "
            "interpreters, not forked",
            "each imports rclpy and the blocks again: about 3 s more for five nodes on two "
            "cores to reach step 0, and the loop up to 1.6x slower (docs/performance.md)",
        )
    return ok


def preload(modules):
    """Import rclpy and the node ``modules`` here, once, before any fork."""
    import importlib

    import rclpy  # noqa: F401  (imported, not initialised: no DDS before the fork)
    from rclpy.experimental import EventsExecutor  # noqa: F401

    return {m: importlib.import_module(m) for m in modules}


def _set_name(name: str, argv: list[str]):
    """What ``ps``, ``top`` and ``pgrep`` show: the node's command line as its console script
    would have it (setproctitle), and its name (15 bytes at most, PR_SET_NAME)."""
    try:
        import setproctitle

        setproctitle.setproctitle(" ".join(argv))
    except ImportError:  # pragma: no cover - pinned in requirements.txt
        pass
    try:
        ctypes.CDLL(None).prctl(15, name.encode()[:15], 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


def _child(name, main, argv, env, log_fd, out_fd) -> int:
    os.setsid()
    _set_name(name, argv)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(out_fd, 1)
    os.dup2(log_fd, 2)
    os.closerange(3, os.sysconf("SC_OPEN_MAX"))
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGPIPE):
        signal.signal(s, signal.SIG_DFL if s != signal.SIGINT else signal.default_int_handler)
    os.environ.clear()
    os.environ.update(env)
    sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), line_buffering=True)
    sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), line_buffering=True)
    sys.argv = argv
    # /proc/PID/environ shows the launcher's environment at its exec, not this one: say it
    ros = {k: v for k, v in sorted(env.items()) if k.startswith(("ROS_", "RMW_"))}
    print(f"forked node {name}: pid {os.getpid()}, environment {ros}", file=sys.stderr)
    try:
        main(argv[1:])
        return 0
    except SystemExit as exc:
        code = exc.code
        if code is None or isinstance(code, int):
            return code or 0
        print(code, file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BaseException:
        traceback.print_exc()
        return 1


class ForkedNode:
    """A node's ``main(argv[1:])`` in a process forked from this one.

    ``env`` is its whole environment; its stderr, and its stdout unless ``pipe``, go to
    ``log`` (a path); with ``pipe``, :attr:`stdout` reads its standard output as text.
    """

    def __init__(self, name: str, main, argv: list[str], env: dict, log, pipe: bool = False):
        log_fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        r, w = os.pipe() if pipe else (None, log_fd)
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the node: never returns into the launcher
            status = 1
            try:
                status = _child(name, main, argv, env, log_fd, w)
            finally:
                for f in (sys.stdout, sys.stderr):
                    try:
                        f.flush()
                    except Exception:  # noqa: BLE001 - a closed pipe: nothing more to say
                        pass
                os._exit(status)
        self.pid, self.args, self.returncode = pid, argv, None
        os.close(log_fd)
        self.stdout = None
        if pipe:
            os.close(w)
            self.stdout = open(r, encoding="utf-8", errors="replace")

    def poll(self):
        """Its exit status (negative: killed by that signal), None while it runs."""
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere
                self.returncode = -1
                return self.returncode
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None):
        """Wait for it to end; :class:`subprocess.TimeoutExpired` after ``timeout`` s."""
        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if end is not None and time.monotonic() >= end:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(0.01)
        return self.returncode

    def send_signal(self, sig):
        """Signal it, if it still runs."""
        if self.poll() is None:
            os.kill(self.pid, sig)

    def terminate(self):
        self.send_signal(signal.SIGTERM)

    def kill(self):
        self.send_signal(signal.SIGKILL)
