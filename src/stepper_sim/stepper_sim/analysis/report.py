"""Text reports of an analysis and of a bag's contents."""

from __future__ import annotations

__all__ = ["format_report", "format_info", "format_deadlines"]


def format_deadlines(d: dict) -> str:
    """The deadline figures of a paced run (:func:`stepper_sim.pacing.lateness_figures`)."""
    return (
        f"paced at real-time factor {d['realtime_factor']:g} ({d['step_period_us']:.0f} us a "
        f"step): {d['deadline_misses']} of {d['steps']} steps missed their deadline "
        f"({100 * d['miss_share']:.2f} %), lateness p50 {d['lateness_p50_us']:.0f} us, p99 "
        f"{d['lateness_p99_us']:.0f} us, max {d['lateness_max_us']:.0f} us, longest run of "
        f"misses {d['longest_miss_run']} steps"
    )


def format_report(r: dict) -> str:
    """The figures of :func:`~stepper_sim.analysis.metrics.analyze` as text."""
    w = r["window_s"]
    lines = [
        f"bag: {r['bag']}  ({r['simulated_s']:g} s simulated, {r['samples']} samples)"
        + (f", set {r['controller_set']}" if "controller_set" in r else ""),
        f"RMS e_theta over [{w[0]:g}, {w[1]:g}] s (21), measured position: "
        f"{r['rms_e_theta_rad']:.4e} rad",
        f"RMS e_theta over [{w[0]:g}, {w[1]:g}] s (21), true position:     "
        f"{r['rms_e_theta_true_rad']:.4e} rad",
        f"RMS e_id over the window: {r['rms_e_id_A']:.4e} A    RMS e_iq: {r['rms_e_iq_A']:.4e} A",
        f"peak phase current {r['peak_phase_current_A']:.3f} A, peak phase voltage "
        f"{r['peak_phase_voltage_V']:.2f} V, bus limit hit: "
        f"{'yes' if r['bus_voltage_limit_hit'] else 'no'}, "
        f"supply current limit hit: {'yes' if r['supply_current_limit_hit'] else 'no'}",
        "",
        "trial  t [s]          RMS e_theta [rad]",
    ]
    if r.get("note"):
        lines.insert(1, f"note: {r['note']}")
    for tr in r["trials"]:
        lines.append(
            f"{tr['trial']:5d}  [{tr['t0_s']:5.1f}, {tr['t1_s']:5.1f})  "
            f"{tr['rms_e_theta_rad']:.4e}"
        )
    if r.get("realtime"):
        lines += ["", format_deadlines(r["realtime"])]
    if r.get("changes"):
        lines += ["", "parameter changes (/parameter_events), at the step each took effect:"]
        for ch in r["changes"]:
            vals = ", ".join(f"{k} = {v!r}" for k, v in ch["values"].items())
            lines.append(f"  t = {ch['t_s']:9.4f} s  step {ch['step']:8d}  {ch['node']}: {vals}")
    per = r.get("periodic")
    if per:
        any_ = next(iter(per.values()))
        w = any_["window_s"]
        lines += [
            "",
            f"periodic part: synchronous average over the last {any_['periods']} "
            f"periods, [{w[0]:g}, {w[1]:g}] s",
            f"{'error':12s} {'RMS total':>11s} {'periodic':>11s} {'rest':>11s}   "
            "largest harmonics k/T* (amplitude)",
        ]
        for name, p in per.items():
            h = p["harmonics"]
            top = sorted(range(len(h)), key=lambda k: -h[k])[:3]
            lines.append(
                f"{name:12s} {p['rms_total']:11.4e} {p['rms_periodic']:11.4e} "
                f"{p['rms_rest']:11.4e}   " + ", ".join(f"k={k}: {h[k]:.2e}" for k in top)
            )
    return "\n".join(lines)


def format_info(info: dict) -> str:
    """What :func:`~stepper_sim.bags.reader.bag_info` found, as text."""
    lines = [
        f"bag: {info['bag']}  ({info['size_bytes'] / 1e6:.1f} MB, {info['messages']} messages, "
        f"{info['simulated_s']:g} s simulated)",
        f"controller set: {info['controller_set'] or '(not recorded)'}",
        *(
            [
                "plant: current-fed (electrical: ideal_current): the current controller's "
                "voltages are recorded, not applied"
            ]
            if info.get("electrical") == "ideal_current"
            else []
        ),
        f"command: {info['command'] or '(not recorded)'}",
        f"integrity: {info['integrity']}",
        f"parameter files stored: {', '.join(info['files']) or '(none)'}",
        "",
        f"{'topic':32s} {'type':34s} {'count':>8s}",
    ]
    for t in info["topics"]:
        lines.append(f"{t['topic']:32s} {t['type']:34s} {t['count']:8d}")
    if info["parameters"]:
        lines.append("")
        for node, values in info["parameters"].items():
            lines.append(f"{node}:")
            lines.extend(f"  {k}: {v}" for k, v in values.items())
    return "\n".join(lines)
