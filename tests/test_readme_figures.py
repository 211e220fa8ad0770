"""Every figure README quotes from this project's own runs equals what the code gives
now: the output of ``make run`` (RMS (21) and per-trial RMS of adaptive learning, N = 15;
also as docs/getting-started.md quotes it), the measured column of the paper's table and
the ratios below it. Each run is the
engine's (the three modes give the same bag), 36 s on the default plant."""

import re

import pytest

from stepper_sim.analysis.report import format_report
from stepper_sim.graph.modes import execute
from stepper_sim.specs import RunSpec

from conftest import CONFIG, MACHINES, ROOT

README = (ROOT / "README.md").read_text()
ROWS = {
    "adaptive learning, N = 5": "adaptive_learning_n5",
    "adaptive learning, N = 15": "adaptive_learning_n15",
    "Padé repetitive, m = 3": "repetitive_pade_m3",
    "Padé repetitive, m = 7": "repetitive_pade_m7",
    "delay-line repetitive (Q filter) ⚑": "repetitive_delay",
    "PI baseline": "pi_baseline",
}


@pytest.fixture(scope="module")
def figures():
    return {
        name: execute(RunSpec(CONFIG / f"{name}.yaml", duration_s=36.0, mode="engine"))[1]
        for name in ROWS.values()
    }


def _significant(x: float, quoted: str) -> str:
    """``x`` written with as many significant digits as ``quoted`` (``0.680e-3``: 3)."""
    mantissa, _, exp = quoted.partition("e")
    digits = len(mantissa.replace(".", "").lstrip("0")) or 1
    return f"{x * 10 ** -int(exp):.{digits}g}" if exp else f"{x:.{digits}g}"


NUMBER = re.compile(r"-?\d+\.\d+(?:e[-+]\d+)?")


def _in_output(line: str, printed: list[str]) -> bool:
    """``line`` is among ``printed``: the same words, and each number within
    :data:`MACHINES` of the printed one."""
    shape = NUMBER.sub("#", line)
    for p in printed:
        if NUMBER.sub("#", p) == shape:
            got = [float(x) for x in NUMBER.findall(p)]
            want = [float(x) for x in NUMBER.findall(line)]
            if all(g == pytest.approx(w, rel=MACHINES) for g, w in zip(got, want)):
                return True
    return False


@pytest.mark.parametrize("page", ["README.md", "docs/getting-started.md"])
def test_the_quoted_make_run_output_is_what_make_run_prints(figures, page):
    text = (ROOT / page).read_text()
    block = re.search(r"Among its output.*?\n\n(.*?)\n\n", text, re.S).group(1)
    quoted = [line.strip() for line in block.splitlines() if line.strip() != "..."]
    printed = [x.strip() for x in format_report(figures["adaptive_learning_n15"]).splitlines()]
    assert len(quoted) >= 3
    for line in quoted:
        assert _in_output(line, printed), (line, [p for p in printed if p.startswith(line[:5])])


def test_a_quoted_figure_off_by_more_than_the_machines_is_found():
    printed = ["RMS e_theta over [32, 36] s (21), measured position: 6.7991e-04 rad"]
    assert _in_output(
        "RMS e_theta over [32, 36] s (21), measured position: 6.7998e-04 rad", printed
    )
    assert not _in_output(
        "RMS e_theta over [32, 36] s (21), measured position: 6.8100e-04 rad", printed
    )
    assert not _in_output(
        "RMS e_theta over [32, 36] s (21), true position: 6.7991e-04 rad", printed
    )


def test_the_measured_column_and_the_ratios_are_the_runs(figures):
    rows = re.findall(r"^\| (.+?) \| ([\d.]+e-\d) \|", README, re.M)
    assert {name for name, _ in rows} == set(ROWS), rows
    for name, quoted in rows:
        got = figures[ROWS[name]]["rms_e_theta_rad"]
        mantissa, _, exp = quoted.partition("e")
        assert _significant(got, quoted) == f"{float(mantissa):g}", (name, got, quoted)
    rms = {k: v["rms_e_theta_rad"] for k, v in figures.items()}
    m = re.search(r"N = 15 / N = 5 = ([\d.]+).*?m = 7 / m = 3 = ([\d.]+)", README)
    assert m, "the ratios line"
    n_ratio = rms["adaptive_learning_n15"] / rms["adaptive_learning_n5"]
    m_ratio = rms["repetitive_pade_m7"] / rms["repetitive_pade_m3"]
    assert (f"{n_ratio:.2f}", f"{m_ratio:.2f}") == m.groups()
