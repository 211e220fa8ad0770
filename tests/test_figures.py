"""Every picture README and docs/ show comes from the current code, and the report pages'
tables of the current defaults are a run's.

- Each picture of the pages is one of ``scripts/figures.py``'s figures, with its alt text,
  and ``docs/figures.json`` (written by ``make figures``) holds the numbers it plots.
- Those numbers are what the code gives now: the per-trial RMS of every set of
  ``stepper compare`` (the convergence figure and README's PI against N = 15), the speed
  filters' responses, the filter map's and the envelope's nominal runs. A change to what
  a figure plots fails here until ``make figures`` has drawn it again.
- docs/results.md's tables of the defaults (Tables II and III as measured, the current-fed
  table, the inferred rig) and docs/envelope.md's row of the default cut-off equal the
  same compare run, to the digits they quote (within the machines' tolerance).
"""

import json
import re
import runpy
from pathlib import Path

import pytest

from conftest import MACHINES, ROOT

FIG = runpy.run_path(str(ROOT / "scripts" / "figures.py"))
FIGURES, numbers = FIG["FIGURES"], FIG["numbers"]
INDEX = json.loads((ROOT / "docs" / "figures.json").read_text())
PAGES = [
    ROOT / "README.md",
    *sorted((ROOT / "docs").glob("*.md")),
    *sorted((ROOT / "docs").glob("*/*.md")),
]
IMAGE = re.compile(r"!\[([^\]]*)\]\(([^)\s]+\.png)\)")
SETS = {
    "adaptive learning, N = 5": "adaptive_learning_n5",
    "adaptive learning, N = 15": "adaptive_learning_n15",
    "Padé repetitive, m = 3": "repetitive_pade_m3",
    "Padé repetitive, m = 7": "repetitive_pade_m7",
    "adaptive N = 5": "adaptive_learning_n5",
    "adaptive N = 15": "adaptive_learning_n15",
    "Padé m = 3": "repetitive_pade_m3",
    "Padé m = 7": "repetitive_pade_m7",
}
PAPER_SETS = [
    "adaptive_learning_n5",
    "adaptive_learning_n15",
    "repetitive_pade_m3",
    "repetitive_pade_m7",
]


def close(got, want, rel=MACHINES) -> bool:
    """``got`` equals ``want`` within ``rel``, element by element through dicts and lists."""
    if isinstance(want, dict):
        return (
            isinstance(got, dict)
            and got.keys() == want.keys()
            and all(close(got[k], want[k], rel) for k in want)
        )
    if isinstance(want, list):
        return len(got) == len(want) and all(close(g, w, rel) for g, w in zip(got, want))
    if isinstance(want, str) or want is None:
        return got == want
    return got == pytest.approx(want, rel=rel, abs=1e-12)


def quoted(got: float, text: str) -> bool:
    """``got`` rounds to the figure ``text`` (``0.680e-3``, ``7.60e-3``, ``0.0111``), or is
    within :data:`MACHINES` of its rounding boundary."""
    value = float(text)
    mantissa = text.partition("e")[0]
    digits = len(mantissa.replace(".", "").lstrip("0")) or 1
    step = 10 ** (int(f"{abs(value):e}".partition("e")[2]) - digits + 1)
    return abs(got - value) <= 0.5 * step + MACHINES * abs(value)


@pytest.fixture(scope="module")
def compare_out(compare_run):
    """The folder that holds the session's ``stepper compare`` outputs in ``compare/``."""
    r, out = compare_run
    assert r.returncode == 0, r.stderr[-2000:]
    return out.parent


@pytest.fixture(scope="module")
def res(compare_out):
    return json.loads((compare_out / "compare" / "results.json").read_text())


def test_every_picture_of_the_pages_is_a_generated_figure_with_its_alt_text():
    shown = set()
    for page in PAGES:
        for alt, src in IMAGE.findall(page.read_text()):
            name = Path(src).stem
            where = f"{page.relative_to(ROOT)}: {src}"
            assert name in FIGURES, f"{where} is not drawn by scripts/figures.py"
            assert (page.parent / src).is_file(), f"{where}: no such file"
            assert alt == FIGURES[name]["alt"], f"{where}: alt text {alt!r}"
            shown.add(name)
    assert shown == set(FIGURES), set(FIGURES) - shown
    assert set(INDEX) == set(FIGURES), "docs/figures.json: run make figures"
    for name, entry in INDEX.items():
        assert entry["command"] == FIGURES[name]["command"], name
        assert entry["alt"] == FIGURES[name]["alt"], name


@pytest.mark.parametrize("name", ["convergence", "pi_against_n15"])
def test_the_compare_figures_plot_what_the_code_gives_now(compare_out, name):
    now = numbers(name, compare_out)
    assert close(now, INDEX[name]["numbers"]), f"docs/{name}.png is stale: run make figures"


def test_the_speed_filter_figure_plots_the_default_filter_as_the_code_gives_it():
    assert close(numbers("speed_filter"), INDEX["speed_filter"]["numbers"], rel=1e-9)
    default = runpy.run_path(str(ROOT / "scripts" / "plot_speed_filter.py"))["DEFAULT_HZ"]
    assert f"constant acceleration, {default:g} Hz" in INDEX["speed_filter"]["numbers"]


def test_the_filter_map_and_the_envelope_at_the_defaults_are_the_runs(res):
    cells = INDEX["filter_map"]["numbers"]
    envelope = INDEX["envelope"]["numbers"]
    for s in (*PAPER_SETS, "repetitive_delay", "pi_baseline"):
        got = res[s]["rms_e_theta_rad"]
        assert close(got, cells[s]["80"]["1"], rel=2e-3), s  # 4 digits and the machines
        assert close(got, envelope[s]["nominal_rms_e_theta_rad"], rel=2e-3), s


def test_a_changed_figure_is_found():
    fig = INDEX["convergence"]["numbers"]
    changed = {k: [v * 1.01 for v in vals] for k, vals in fig.items()}
    assert close(fig, fig) and not close(changed, fig)
    assert not close({**fig, "another_set": [1.0]}, fig)
    assert quoted(0.6799e-3, "0.680e-3") and not quoted(0.6849e-3, "0.680e-3")


def _table(text: str, heading_start: str) -> list[list[str]]:
    """The rows (cells stripped) of the first table after the heading that starts so."""
    part = text[text.index("\n## " + heading_start) :]
    rows = re.findall(r"^\|(.+)\|$", part.split("\n## ", 2)[1], re.M)
    return [[c.strip() for c in r.split("|")] for r in rows[2:]]


def _figure(cell: str) -> str:
    return re.match(r"[\d.]+e-\d", cell.replace("*", "")).group(0)


def test_the_results_pages_tables_of_the_defaults_are_a_runs(res):
    text = (ROOT / "docs" / "results.md").read_text()
    rows = {r[0]: r for r in _table(text, "What it measures")}
    for label in list(SETS)[:4]:
        n = SETS[label]
        assert quoted(res[n]["rms_e_theta_rad"], _figure(rows[label][1])), label
        assert quoted(res[n + "_rig"]["rms_e_theta_rad"], _figure(rows[label][2])), label
    for r in _table(text, "From current-fed to full-order"):
        n = SETS[r[0]]
        for cell, run in zip(r[1:4], (f"{n}@current_fed", f"{n}_pi_current", n)):
            assert quoted(res[run]["rms_e_theta_rad"], _figure(cell)), (r[0], run)
    rig = {r[0].split(",")[0].strip("*"): r[1:5] for r in _table(text, "The paper's 20 Hz")}
    for n, default, inferred in zip(PAPER_SETS, rig["default"], rig["inferred rig"]):
        assert quoted(res[n]["rms_e_theta_rad"], _figure(default)), n
        assert quoted(res[n + "@inferred_rig"]["rms_e_theta_rad"], _figure(inferred)), n


def test_the_envelope_pages_row_of_the_default_cut_off_is_a_runs(res):
    text = (ROOT / "docs" / "envelope.md").read_text()
    head = re.search(r"^\| cut-off \[Hz\] .*$", text, re.M).group(0)
    sets = re.findall(r"\| (\w+): e_theta", head)
    row = next(r for r in _table(text, "The load masses") if r[0].startswith("80"))
    for s, cell in zip(sets, row[3:]):
        e_theta, e_iq = (x.strip() for x in cell.split("/"))
        assert quoted(res[s]["rms_e_theta_rad"], e_theta), s
        assert quoted(res[s]["rms_e_iq_A"], e_iq), s


def test_the_results_pages_sentence_on_a_heavier_link_is_the_runs():
    """A sentence is checked as a figure is: N = 15 with the 20 Hz filter at 1.01x and
    1.5x the load masses, the e_theta results.md quotes, from two engine runs of 36 s."""
    from stepper_interfaces import contract as c
    from stepper_sim.config import load_param_file
    from stepper_sim.graph.modes import execute
    from stepper_sim.specs import RunSpec
    from stepper_sim.studies.plants import SCALED, scaled

    from conftest import CONFIG

    text = " ".join((ROOT / "docs" / "results.md").read_text().split())
    m = re.search(
        r"N = 15 goes from ([\d.]+e-\d) rad at 1\.01x the load masses to ([\d.]+e-\d) rad at "
        r"1\.5x",
        text,
    )
    assert m, "the sentence on a heavier link is not where this test looks for it"
    nominal = load_param_file(CONFIG / "motor.yaml", (c.PLANT,))[c.PLANT]
    for factor, figure in ((1.01, m.group(1)), (1.5, m.group(2))):
        over = {
            **scaled(nominal, SCALED["load masses"], factor),
            f"{c.SPEED_FILTER}.bandwidth_hz": 20.0,
        }
        spec = RunSpec(
            CONFIG / "adaptive_learning_n15.yaml",
            CONFIG / "motor.yaml",
            36.0,
            "engine",
            overrides=over,
        )
        _, r = execute(spec)
        assert quoted(r["rms_e_theta_rad"], figure), (factor, r["rms_e_theta_rad"], figure)


def test_the_pages_speed_loop_crossover_is_plant_checks():
    """The crossover k_omega K_m / J the pages quote for the default plant is the one
    `stepper plant check` computes (it once said 13.8 Hz where the check says 13.98)."""
    from stepper_sim.config import load_run
    from stepper_sim.studies.plantcheck import check_plant

    from conftest import CONFIG

    params = load_run(CONFIG / "adaptive_learning_n15.yaml", CONFIG / "motor.yaml")
    rows, _ = check_plant(params["motor_plant"], 3.0, params)
    hz = next(v for name, v, *_ in rows if name == "speed-loop crossover")
    quotes = []
    for page in ("docs/results.md", "docs/howto/your-motor.md"):
        text = " ".join((ROOT / page).read_text().split())
        quotes += re.findall(r"([\d.]+) Hz on the default plant", text)
        quotes += re.findall(r"default plant the speed loop crosses over at ([\d.]+) Hz", text)
    assert len(quotes) >= 3, quotes
    for q in quotes:
        assert float(q) == pytest.approx(hz, abs=0.005), (q, hz)


def test_the_loops_figures_plot_what_the_code_gives_now(tmp_path):
    """The Bode figure's linearised margins of the PI baseline and the harmonics figure's
    gains, recomputed from the code (the measured points are drawn, not compared: their
    last digits differ between CPUs)."""
    from stepper_sim.studies import harmonics, loops

    from conftest import CONFIG

    report = loops.analyse(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml")
    (tmp_path / "loops_pi_baseline").mkdir()
    kept = {k: v for k, v in report.items() if not k.startswith("_")}  # as loops.json has it
    (tmp_path / "loops_pi_baseline" / "loops.json").write_text(json.dumps(kept))
    h = harmonics.analyse(CONFIG / "motor.yaml", CONFIG)
    (tmp_path / "harmonics").mkdir()
    (tmp_path / "harmonics" / "harmonics.json").write_text(json.dumps(h))
    for name in ("loops_bode", "learning_harmonics"):
        now = json.loads(json.dumps(numbers(name, tmp_path)))
        assert close(now, INDEX[name]["numbers"]), f"docs/{name}.png is stale: run make figures"
