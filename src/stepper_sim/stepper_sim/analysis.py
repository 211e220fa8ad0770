"""Offline analysis of a recorded run, from the bag alone.

The performance index of the paper is (21)::

    RMS_e_theta,[32,36] s = sqrt( 1/4 int_32^36 e_theta(t)^2 dt )

evaluated on the samples t_k in the window (rectangle rule, t_k in
[t0, t1)). Per-trial RMS uses the same formula over each period
[j T*, (j + 1) T*). Only the topics an analysis needs are read, and arrays
are decoded straight from their CDR bytes with numpy.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from stepper_interfaces import contract as c
from stepper_interfaces.cdr import array_data_offset


class BagError(ValueError):
    """A bag that cannot be analysed; the message says why in one line."""


def _one_line(exc) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _check_mcap(path: Path):
    """A bag whose MCAP file has no valid footer and summary was not closed (or was cut)."""
    from mcap.reader import make_reader

    files = sorted(path.glob("*.mcap"))
    for f in files:
        try:
            with open(f, "rb") as fh:
                summary = make_reader(fh).get_summary()
        except Exception as exc:
            raise BagError(f"{path}: {f.name} is truncated or damaged ({_one_line(exc)}); "
                           f"try `stepper bag repair {path}`") from None
        if summary is None:
            raise BagError(f"{path}: {f.name} has no summary (its writer did not close it); "
                           f"try `stepper bag repair {path}`")


def _reader(path):
    from rosbags.rosbag2 import Reader

    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_dir() and not any(path.iterdir()):
        raise BagError(f"{path}: empty folder, not a bag")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises several types for broken bags
        raise BagError(f"{path}: not a readable rosbag2 bag ({_one_line(exc)}); if its recorder died, "
                       f"try `stepper bag repair {path}`") from None
    try:
        _check_mcap(path)
    except BagError:
        reader.close()
        raise
    return reader


def read_arrays(path, topics) -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
    """Float64MultiArray topics of a bag: topic -> (element names, array [n_msgs, n_fields]).

    The element names come from the recorded layout labels, not from the
    contract, so a bag stays readable when the contract grows.
    """
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    reader = _reader(path)
    try:
        conns = [x for x in reader.connections if x.topic in topics]
        missing = set(topics) - {x.topic for x in conns}
        if missing:
            raise BagError(f"{path}: not a stepper bag (no topic {sorted(missing)[0]})")
        raw: dict[str, list] = {t: [] for t in topics}
        try:
            for conn, _t, data in reader.messages(connections=conns):
                raw[conn.topic].append(data)
        except Exception as exc:
            raise BagError(f"{path}: bag is damaged ({_one_line(exc)})") from None
    finally:
        reader.close()
    out = {}
    for topic, msgs in raw.items():
        if not msgs:
            raise BagError(f"{path}: topic {topic} has no messages")
        first = store.deserialize_cdr(msgs[0], c.ARRAY)
        names = tuple(first.layout.dim[0].label.split(","))
        off, n = array_data_offset(msgs[0]), len(names)
        buf = b"".join(m[off:off + 8 * n] for m in msgs)
        out[topic] = (names, np.frombuffer(buf, dtype="<f8").reshape(len(msgs), n))
    return out


def column(table, name) -> np.ndarray:
    names, arr = table
    return arr[:, names.index(name)]


def times(table) -> np.ndarray:
    return column(table, "stamp_sec") + column(table, "stamp_nanosec") * 1e-9


def rms(t, x, t0, t1) -> float:
    """Discrete (21): sqrt(mean x^2) over the samples with t0 <= t < t1."""
    sel = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    if not sel.any():
        return math.nan
    return float(np.sqrt(np.mean(x[sel] ** 2)))


def run_info(path) -> dict:
    """The run's own description stored in the bag's metadata (custom_data)."""
    import yaml

    _reader(path).close()                       # a clear error for what is not a bag
    try:
        doc = yaml.safe_load((Path(path) / "metadata.yaml").read_text())
        meta = doc["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        meta = {}
    out = dict(meta)
    if "stepper.params" in out:
        try:
            out["params"] = json.loads(out["stepper.params"])
        except ValueError:
            pass
    return out


PREFIXES = {c.POSITION_OUTPUT.name: "pos.", c.CURRENT_OUTPUT.name: "cur.", c.TRUE_STATE.name: "true."}


def load_columns(path, topics=tuple(PREFIXES)) -> dict[str, np.ndarray]:
    """Columns of a bag keyed like :func:`stepper_sim.engine.run_blocks` returns them."""
    tables = read_arrays(path, list(topics))
    cols = {}
    for topic, table in tables.items():
        names, arr = table
        for j, name in enumerate(names):
            cols[PREFIXES[topic] + name] = arr[:, j]
    first = tables[topics[0]]
    cols["t"] = times(first)
    lengths = {len(v) for v in cols.values()}
    if len(lengths) != 1:
        raise BagError(f"{path}: topics hold different message counts {sorted(lengths)}")
    return cols


def analyze(path, window=(32.0, 36.0), period_s: float | None = None) -> dict:
    """Performance figures of a recorded run. Raises :class:`BagError` for a bag it cannot use."""
    info = run_info(path)
    if period_s is None:
        period_s = info.get("params", {}).get(c.POSITION_CONTROLLER, {}).get("period_s", 4.0)
    r = analyze_arrays(load_columns(path), window, period_s, label=str(path))
    r["controller_set"] = info.get("stepper.controller_set", "?")
    return r


def analyze_arrays(cols, window=(32.0, 36.0), period_s: float = 4.0, label: str = "") -> dict:
    """The figures of :func:`analyze` from columns (a bag's or an in-memory run's)."""
    t = cols["t"]
    end = float(t[-1])
    t0, t1 = window
    if t1 > end + 1e-9 or t0 >= t1 or t0 < 0:
        raise BagError(f"{label}: run covers [0, {end:g}] s, too short for the window [{t0:g}, {t1:g}] s")
    e_theta = cols["pos.e_theta_rad"]
    e_theta_true = cols["true.theta_rad"] - cols["pos.theta_ref_rad"]
    n_trials = int(math.floor(end / period_s + 1e-9))
    trials = [{"trial": j + 1, "t0_s": j * period_s, "t1_s": (j + 1) * period_s,
               "rms_e_theta_rad": rms(t, e_theta, j * period_s, (j + 1) * period_s)}
              for j in range(n_trials)]
    ia, ib = cols["true.i_a_A"], cols["true.i_b_A"]
    return {
        "bag": label,
        "simulated_s": end,
        "samples": int(len(t)),
        "window_s": [t0, t1],
        "rms_e_theta_rad": rms(t, e_theta, t0, t1),
        "rms_e_theta_true_rad": rms(t, e_theta_true, t0, t1),
        "rms_e_id_A": rms(t, cols["cur.e_id_A"], t0, t1),
        "rms_e_iq_A": rms(t, cols["cur.e_iq_A"], t0, t1),
        "max_abs_e_theta_rad": float(np.max(np.abs(e_theta))),
        "peak_phase_current_A": float(np.max(np.maximum(np.abs(ia), np.abs(ib)))),
        "peak_current_vector_A": float(np.max(np.hypot(ia, ib))),
        "peak_phase_voltage_V": float(np.max(np.maximum(np.abs(cols["true.u_a_V"]), np.abs(cols["true.u_b_V"])))),
        "bus_voltage_limit_hit": bool(np.any(cols["true.voltage_saturated"] > 0.5)),
        "supply_current_limit_hit": bool(np.any(cols["true.supply_current_limited"] > 0.5)),
        "period_s": period_s,
        "trials": trials,
    }


def format_report(r: dict) -> str:
    w = r["window_s"]
    lines = [
        f"bag: {r['bag']}  ({r['simulated_s']:g} s simulated, {r['samples']} samples)"
        + (f", set {r['controller_set']}" if "controller_set" in r else ""),
        f"RMS e_theta over [{w[0]:g}, {w[1]:g}] s (21), measured position: {r['rms_e_theta_rad']:.4e} rad",
        f"RMS e_theta over [{w[0]:g}, {w[1]:g}] s (21), true position:     {r['rms_e_theta_true_rad']:.4e} rad",
        f"RMS e_id over the window: {r['rms_e_id_A']:.4e} A    RMS e_iq: {r['rms_e_iq_A']:.4e} A",
        f"peak phase current {r['peak_phase_current_A']:.3f} A, peak phase voltage "
        f"{r['peak_phase_voltage_V']:.2f} V, bus limit hit: {'yes' if r['bus_voltage_limit_hit'] else 'no'}, "
        f"supply current limit hit: {'yes' if r['supply_current_limit_hit'] else 'no'}",
        "",
        "trial  t [s]          RMS e_theta [rad]",
    ]
    for tr in r["trials"]:
        lines.append(f"{tr['trial']:5d}  [{tr['t0_s']:5.1f}, {tr['t1_s']:5.1f})  {tr['rms_e_theta_rad']:.4e}")
    return "\n".join(lines)


def bag_info(path) -> dict:
    """Topics, types, counts, simulated duration, controller set and parameters of a bag."""
    reader = _reader(path)
    try:
        topics = [{"topic": x.topic, "type": x.msgtype, "count": x.msgcount} for x in reader.connections]
        start, end = reader.start_time, reader.end_time
        count = reader.message_count
    finally:
        reader.close()
    files = sorted(Path(path).glob("*.mcap"))
    meta = run_info(path)
    return {
        "bag": str(path),
        "size_bytes": sum(f.stat().st_size for f in files),
        "messages": count,
        "simulated_s": (end - start) * 1e-9 if count else 0.0,
        "start_s": start * 1e-9 if count else 0.0,
        "topics": topics,
        "controller_set": meta.get("stepper.controller_set"),
        "command": meta.get("stepper.command"),
        "parameters": meta.get("params"),
        "files": sorted(k[len("stepper.file."):] for k in meta if k.startswith("stepper.file.")),
    }


def format_info(info: dict) -> str:
    lines = [f"bag: {info['bag']}  ({info['size_bytes'] / 1e6:.1f} MB, {info['messages']} messages, "
             f"{info['simulated_s']:g} s simulated)",
             f"controller set: {info['controller_set'] or '(not recorded)'}",
             f"command: {info['command'] or '(not recorded)'}",
             f"parameter files stored: {', '.join(info['files']) or '(none)'}", "",
             f"{'topic':32s} {'type':34s} {'count':>8s}"]
    for t in info["topics"]:
        lines.append(f"{t['topic']:32s} {t['type']:34s} {t['count']:8d}")
    if info["parameters"]:
        lines.append("")
        for node, values in info["parameters"].items():
            lines.append(f"{node}:")
            lines.extend(f"  {k}: {v}" for k, v in values.items())
    return "\n".join(lines)
