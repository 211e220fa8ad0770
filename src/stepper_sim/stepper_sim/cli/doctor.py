"""``stepper doctor``: what this machine will run, and which slower paths it would take.

Each line names one choice that changes the speed of a run by 1.5x or more: compiled or
plain Python, the ahead-of-time module and the laws it holds, forked or console-script
nodes, the CPU placement, and the cache folder; then the DDS environment every ROS process
of a run gets. Nothing here imports numba, rclpy or DDS.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
from pathlib import Path

from stepper_control import jit
from stepper_interfaces import contract as c

__all__ = ["report"]


def _size_mib(folder: Path) -> float:
    total = 0
    for f in folder.rglob("*") if folder.is_dir() else ():
        try:
            total += f.stat().st_size if f.is_file() else 0
        except OSError:
            pass
    return total / 2**20


def _law(tree) -> str:
    """The first law module (``stepper_control.laws.NAME``) named in a type-key tree."""
    if isinstance(tree, str):
        parts = tree.split(".")
        if len(parts) > 3 and tree.startswith("stepper_control.laws."):
            return parts[2]
        return ""
    if isinstance(tree, list):
        for x in tree:
            name = _law(x)
            if name:
                return name
    return ""


def _aot_laws() -> list[str]:
    """``position law + current law`` of every engine loop in the ahead-of-time module."""
    out = []
    for fn, key in jit.aot_listing().values():
        if fn == "stepper_sim.graph.engine:loop":
            blocks = key[0][1]  # LoopBlocks' fields: plant, its state, filter, its state, ...
            out.append(f"{_law(blocks[4]) or '?'} + {_law(blocks[6]) or '?'}")
    return sorted(set(out))


def report() -> list[str]:
    """The lines of ``stepper doctor``."""
    from ..graph.forked import can_fork

    lines = []
    if jit.enabled:
        from importlib.metadata import version

        lines.append(f"compiled: yes, numba {version('numba')} (the blocks as machine code)")
    else:
        why = (
            "numba is not installed"
            if importlib.util.find_spec("numba") is None
            else ("NUMBA_DISABLE_JIT is set")
        )
        lines.append(f"compiled: no, {why}: {jit.PLAIN_COST}")
    cache = Path(os.environ["NUMBA_CACHE_DIR"])
    lines.append(
        f"cache: {cache} ({_size_mib(cache):.1f} MiB), keyed on source digest "
        f"{jit.SOURCE_DIGEST} of {', '.join(jit.PACKAGES)}, Python, numba and numpy"
    )
    if jit.aot_built():
        laws = _aot_laws()
        lines.append(
            f"ahead-of-time module: {jit.aot_path()}, loops for {len(laws)} law pairings "
            f"(position + current): {'; '.join(laws)}"
        )
    else:
        lines.append(f"ahead-of-time module: not built ({jit.aot_path()}): {jit.JIT_COST}")
    cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    lines.append(f"C compiler (ahead-of-time build only): {cc or 'none found'}")
    if can_fork():
        lines.append("nodes (processes mode): forked from the command's process")
    else:
        lines.append("nodes (processes mode): console scripts (this process has other threads)")
    setarch = shutil.which("setarch")
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    lines.append(
        f"CPU placement: default 'split' over the {cores} cores this process may use; "
        + (
            f"console-script nodes under {setarch} -R (one address layout)"
            if setarch
            else "setarch not found: console-script nodes at random address layouts (1.6x)"
        )
    )
    env = {k: os.environ.get(k, "(unset)") for k in DDS_ENV}
    lines.append(
        "DDS here: "
        + ", ".join(f"{k}={v}" for k, v in env.items())
        + "; every run sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (unless --network) and "
        "runs on the exported ROS_DOMAIN_ID, else leases one of its own in 1..100 (unless "
        f"--domain-id, {c.DOMAIN_IDS[0]}..{c.DOMAIN_IDS[1]}); a domain another run holds "
        "is refused"
    )
    return lines


DDS_ENV = (
    "ROS_DOMAIN_ID",
    "ROS_AUTOMATIC_DISCOVERY_RANGE",
    "ROS_LOCALHOST_ONLY",
    "RMW_IMPLEMENTATION",
    "FASTRTPS_DEFAULT_PROFILES_FILE",
)
"""The environment variables that decide where DDS discovers and with which middleware."""
