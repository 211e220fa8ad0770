"""Every figure README and docs/ show, drawn from the current code: ``make figures``.

Usage: python scripts/figures.py [NAME ...]   (default: every figure of FIGURES)

Each figure is drawn by its command (engine mode, on the default plant; about 8 minutes
for all of them here), copied to ``docs/NAME.png``, and its entry in
``docs/figures.json`` written: the command, the alt text the pages give it and the
numbers it plots. ``tests/test_figures.py`` recomputes those numbers from the code and
fails when they differ, and checks that every picture of the pages is one of these,
with its alt text: a change to what a figure plots fails the tests until
``make figures`` has drawn it again.
"""

from __future__ import annotations

import json
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
OUT = ROOT / "out"
INDEX = DOCS / "figures.json"
STEPPER = [str(Path(sys.executable).with_name("stepper"))]

FIGURES = {
    "pi_against_n15": dict(
        command="python examples/plot_pi_against_n15.py",
        drawn="out/pi_against_n15.png",
        alt="The position error e_theta over 36 s of the PI baseline and of adaptive "
        "learning with N = 15 on the default plant, with their RMS over the last trial, "
        "32 to 36 s",
    ),
    "convergence": dict(
        command="stepper compare --out out/compare",
        drawn="out/compare/convergence.png",
        alt="The RMS of e_theta in each 4 s trial of every controller set, on a log "
        "scale: dashed the rig-like variants, stars the paper's values of Tables II and III",
    ),
    "speed_filter": dict(
        command="python scripts/plot_speed_filter.py out/speed_filter.png",
        drawn="out/speed_filter.png",
        alt="Gain, phase and group delay of the speed estimate against frequency: the "
        "2-state filter at 20 Hz and the 3-state filter of ref. 21 at 20 Hz and at "
        "the sets' 80 Hz",
    ),
    "filter_map": dict(
        command="stepper robustness --filter-map --out out/filter_map",
        drawn="out/filter_map/filter_map.png",
        alt="The speed filter's cut-off against the load masses: where every controller "
        "set runs without a trip and within 2x of its nominal RMS of e_theta",
    ),
    "envelope": dict(
        command="stepper robustness --boundary --out out/envelope",
        drawn="out/envelope/envelope.png",
        alt="For each plant parameter, the range of factors around nominal in which "
        "each controller set keeps its RMS of e_theta within 2x (dark) and does not "
        "trip (light)",
    ),
    "loops_bode": dict(
        command="stepper loops --config config/pi_baseline.yaml --measure "
        "--out out/loops_pi_baseline",
        drawn="out/loops_pi_baseline/bode.png",
        alt="Bode plots of the PI baseline's current, speed and position loops, each "
        "broken at its input, linearised (lines) and measured by injection on the "
        "simulation (circles)",
    ),
    "learning_harmonics": dict(
        command="stepper loops --harmonics --out out/harmonics",
        drawn="out/harmonics/harmonics.png",
        alt="The learning terms' gains at the harmonics k/T* of every set against the PI "
        "integral's, the Padé approximant's error there, and the current loops' "
        "sensitivity",
    ),
}
"""Each figure: the command that draws it (from the repository), the file it draws and
the alt text of the pages that show it."""


def _sig(x: float) -> float:
    return float(f"{x:.4g}")


def numbers(name: str, out: Path = OUT) -> dict:
    """The numbers figure ``name`` plots, from the outputs of its command under ``out``
    (``pi_against_n15`` and ``convergence``: ``out/compare/results.json``)."""
    if name in ("convergence", "pi_against_n15"):
        res = json.loads((out / "compare" / "results.json").read_text())
        sets = ("pi_baseline", "adaptive_learning_n15") if name == "pi_against_n15" else res
        return {
            n: [_sig(t["rms_e_theta_rad"]) for t in res[n]["trials"]]
            for n in sets
            if "@" not in n and "trials" in res[n]
        }
    if name == "speed_filter":
        return runpy.run_path(str(ROOT / "scripts" / "plot_speed_filter.py"))["numbers"]()
    if name == "filter_map":
        doc = json.loads((out / "filter_map" / "filter_map.json").read_text())
        return {
            s: {
                hz: {
                    f: "trip" if r.get("trip") else _sig(r["rms_e_theta_rad"])
                    for f, r in loads.items()
                }
                for hz, loads in per.items()
            }
            for s, per in doc["cells"].items()
        }
    if name == "envelope":
        doc = json.loads((out / "envelope" / "envelope.json").read_text())
        return {
            s: {"nominal_rms_e_theta_rad": _sig(d["nominal_rms_e_theta_rad"])}
            for s, d in doc.items()
        }
    if name == "loops_bode":
        doc = json.loads((out / "loops_pi_baseline" / "loops.json").read_text())
        return {
            loop: {k: _sig(e[k]) for k in ("crossover_hz", "phase_margin_deg")}
            for loop, e in doc["loops"].items()
        }
    if name == "learning_harmonics":
        doc = json.loads((out / "harmonics" / "harmonics.json").read_text())

        def sig(x):
            return x if x is None or isinstance(x, str) else _sig(x)

        return {
            s: {k: [sig(x) for x in e[k]] for k in ("position_gain_A_s_rad", "current_gain_V_A")}
            | {"current_sensitivity_at_harmonics": [_sig(x) for x in e["current_s_at_harmonics"]]}
            for s, e in doc["sets"].items()
        } | {"pade_error": {m: [_sig(x) for x in v] for m, v in doc["pade_error"].items()}}
    raise KeyError(name)


def draw(name: str) -> None:
    """Run figure ``name``'s command and copy its picture to ``docs/``."""
    fig = FIGURES[name]
    words = fig["command"].split()
    cmd = [sys.executable, *words[1:]] if words[0] == "python" else [*STEPPER, *words[1:]]
    print(f"figures: {name}: {fig['command']}", flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    shutil.copyfile(ROOT / fig["drawn"], DOCS / f"{name}.png")


def main(names) -> int:
    index = json.loads(INDEX.read_text()) if INDEX.exists() else {}
    if "pi_against_n15" in names and "convergence" not in names:
        names = [*names, "convergence"]  # its numbers come from the compare run
    names = sorted(names, key=list(FIGURES).index)
    for name in names:
        draw(name)
    for name in names:
        index[name] = {
            "command": FIGURES[name]["command"],
            "alt": FIGURES[name]["alt"],
            "numbers": numbers(name),
        }
    INDEX.write_text(json.dumps(index, indent=1, sort_keys=True) + "\n")
    print(f"figures: {INDEX.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    unknown = set(sys.argv[1:]) - set(FIGURES)
    if unknown:
        sys.exit(f"figures.py: no figure {sorted(unknown)[0]!r}; figures: {', '.join(FIGURES)}")
    sys.exit(main(sys.argv[1:] or list(FIGURES)))
