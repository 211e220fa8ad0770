"""Direct tests of single equations against independent formulas: the RMS (21), the
reference filter (20), the position loop (2), (3), (10) and the current loop (11) with
its Park transforms, and a bag read back against the engine's own columns."""

import json
import math

import numpy as np
import pytest

from stepper_control.controllers import CurrentController, PositionController
from stepper_sim.analysis.metrics import KERNEL_COLUMNS, rms
from stepper_sim.bags.reader import load_columns
from stepper_sim.config import load_run, validate_section
from stepper_sim.graph.engine import run_columns, run_engine

from conftest import CONFIG

TS = 2.5e-4


def test_rms_21_is_the_root_mean_square_over_the_window():
    t = np.arange(200001) * TS  # 0 .. 50 s
    x = 3e-3 * np.sin(2 * math.pi * 0.25 * t) + 1e-3
    # over whole periods: sqrt(A^2 / 2 + c^2)
    assert rms(t, x, 32.0, 36.0) == pytest.approx(math.sqrt(4.5e-6 + 1e-6), rel=1e-9)
    sel = (t >= 32.0) & (t < 36.0)
    assert sel.sum() == 16000  # t_k in [32, 36): 16000 samples
    assert math.isnan(rms(t, x, 60.0, 64.0))  # no sample in the window


def reference(**over):
    v = validate_section("position_controller", {"algorithm": "pi", **over})
    return PositionController(v)


def test_reference_20_reaches_the_analytic_steady_state():
    """theta* = pi + A |G(jw)| sin(w t + arg G(jw)), G = p^3 / (s + p)^3, once the filter's
    transient (triple pole at -12 rad/s) has died out; its derivative likewise."""
    pc = reference()
    A, p, w = 1.2, 12.0, 2 * math.pi / 4.0
    G = p**3 / (1j * w + p) ** 3
    out = np.array([pc.step(math.pi, 0.0, 0.0, 0.0)[:2] for _ in range(16001 * 2)])
    t = np.arange(len(out)) * TS
    tail = t >= 4.0
    th = math.pi + A * abs(G) * np.sin(w * t + np.angle(G))
    dth = A * abs(G) * w * np.cos(w * t + np.angle(G))
    np.testing.assert_allclose(out[tail, 0], th[tail], atol=1e-9)
    np.testing.assert_allclose(out[tail, 1], dth[tail], atol=1e-8)
    assert out[0, 0] == math.pi and out[0, 1] == 0.0  # theta*(0) = pi, at rest
    # from rest the filter's output starts as the input's third integral: (A w) t^4 p^3 / 24
    k = np.arange(1, 5)  # t <= 1 ms: the next term is 3 p t / 5 < 1 % of this one
    early = A * w * (k * TS) ** 4 * p**3 / 24
    np.testing.assert_allclose(out[1:5, 0] - math.pi, early, rtol=0.01)


def test_position_loop_2_3_10():
    """With the PI law at ki = 0 the learning term is zero: i_q* = -k_omega e_omega - k_v
    e_theta with e_theta = theta - theta*, omega* = -k_theta e_theta + dtheta*, e_omega =
    w_hat - omega*."""
    pc = reference(ki_omega=0.0, k_theta=13.0, k_omega=5.0, k_v=-2.0)
    theta, w_hat = math.pi + 0.01, 0.3
    th_ref, dth_ref, th_m, e_th, w_ref, w_h, e_w, learn, dlearn, i_d, i_q = pc.step(
        theta, w_hat, 1.0, -0.5
    )
    assert (th_ref, dth_ref, th_m, w_h) == (math.pi, 0.0, theta, w_hat)
    assert e_th == pytest.approx(0.01, abs=1e-15)
    assert w_ref == pytest.approx(-13.0 * 0.01)
    assert e_w == pytest.approx(0.3 + 0.13)
    assert (learn, dlearn, i_d) == (0.0, 0.0, 0.0)
    assert i_q == pytest.approx(-5.0 * 0.43 + 2.0 * 0.01)


def test_current_loop_11_with_its_park_transforms():
    """u_d = L0 (-N_r w i_q - k_id/r_d e_id), u_q = L0 (N_r w i_d - k_iq/r_q e_iq + dlearn) with
    (i_d, i_q) the Park transform of (i_a, i_b) at N_r theta, and (u_a, u_b) the inverse one
    (PI current loops at step 0: their integrals are still zero)."""
    v = validate_section("current_controller", {"algorithm": "pi"})
    cc = CurrentController(v)
    theta, w, i_a, i_b, i_d_ref, i_q_ref, dlearn = 0.1234, 2.0, 1.5, -0.7, 0.0, 1.1, 3.0
    x = 50 * theta
    i_d = math.cos(x) * i_a + math.sin(x) * i_b
    i_q = -math.sin(x) * i_a + math.cos(x) * i_b
    L0, g = 3.5e-3, 9.0 / 3.5e-3
    u_d = L0 * (-50 * w * i_q - g * (i_d - i_d_ref))
    u_q = L0 * (50 * w * i_d - g * (i_q - i_q_ref) + dlearn)
    u_a, u_b = math.cos(x) * u_d - math.sin(x) * u_q, math.sin(x) * u_d + math.cos(x) * u_q
    out = cc.step(theta, w, i_a, i_b, i_d_ref, i_q_ref, dlearn)
    np.testing.assert_allclose(
        out,
        [u_a, u_b, u_d, u_q, i_d, i_q, i_d - i_d_ref, i_q - i_q_ref, 0.0, 0.0, i_d_ref, i_q_ref],
        rtol=1e-12,
        atol=1e-12,
    )
    # the inverse Park transform preserves the voltage vector's length
    assert math.hypot(out[0], out[1]) == pytest.approx(math.hypot(u_d, u_q), rel=1e-12)


def test_the_controllers_give_their_laws_step_k_and_t_k():
    """Over 40 samples the adaptive learning laws of both loops, stepped by hand with k and
    t_k = k Ts and the loop's own errors, give what the controllers output."""
    from stepper_control.laws import CURRENT_LAWS, POSITION_LAWS

    vp = validate_section("position_controller", {"algorithm": "adaptive_learning"})
    vc = validate_section("current_controller", {"algorithm": "adaptive_learning"})
    pc, cc = PositionController(vp), CurrentController(vc)
    pl, cl = POSITION_LAWS["adaptive_learning"], CURRENT_LAWS["adaptive_learning"]
    (lp, lps), (lc, lcs) = pl.build(vp, TS), cl.build(vc, TS)
    for k in range(40):
        theta, w, i_a, i_b = math.pi + 1e-3 * k, 0.05 * k, 0.3 - 0.01 * k, 0.02 * k
        out = pc.step(theta, w, i_a, i_b)
        x = 50 * theta
        i_d = math.cos(x) * i_a + math.sin(x) * i_b
        i_q = -math.sin(x) * i_a + math.cos(x) * i_b
        e_th, e_w, learn, dlearn, i_q_ref = out[3], out[6], out[7], out[8], out[10]
        base = i_q_ref - learn
        assert pl.step(lp, lps, k, k * TS, e_th, e_w, i_q, base) == (learn, dlearn)
        cur = cc.step(theta, w, i_a, i_b, 0.0, i_q_ref, dlearn)
        L0, g = 3.5e-3, 9.0 / 3.5e-3
        v_d = L0 * (-50 * w * i_q - g * i_d)
        v_q = L0 * (50 * w * i_d - g * (i_q - i_q_ref) + dlearn)
        q = cl.step(lc, lcs, k, k * TS, i_d, i_q - i_q_ref, w, i_d, i_q, v_d, v_q)
        assert q == pytest.approx((cur[8], cur[9]), rel=1e-12, abs=1e-15)
    assert learn != 0.0 and cur[9] != 0.0  # the laws did act


def test_a_bag_reads_back_as_the_engine_columns(tmp_path):
    params = load_run(CONFIG / "adaptive_learning_n15.yaml", CONFIG / "motor.yaml")
    mem = run_columns(params, 0.5)
    run_engine(params, 0.5, bag=tmp_path / "bag")
    cols = load_columns(tmp_path / "bag")
    assert set(cols) >= set(mem)
    np.testing.assert_allclose(cols["t"], mem["t"], rtol=0, atol=1e-12)  # sec + nsec vs k Ts
    for key in set(mem) - {"t"}:
        assert np.array_equal(cols[key], mem[key]), key


def _synthetic_columns(n=None, seed=3):
    """Columns of a made-up run (10.5 s, or n samples): random errors, currents, voltages
    and flags."""
    n = n if n is not None else round(10.5 / TS) + 1
    rng = np.random.default_rng(seed)
    cols = {"t": np.arange(n) * TS}
    for key in KERNEL_COLUMNS[:-2]:  # the figures' columns but their two limit flags
        cols[key] = rng.standard_normal(n) * rng.uniform(0.1, 3.0)
    cols["true.voltage_saturated"] = np.zeros(n)
    cols["true.supply_current_limited"] = (np.arange(n) == n - 7).astype(float)
    return cols


@pytest.mark.parametrize(
    "chunk, periods",
    [(None, 2), (97, 2), (999, 3), (16000, 2)],
    ids=["whole", "97", "999", "16000"],
)
def test_the_figures_of_a_run_by_independent_formulas_in_any_chunks(chunk, periods):
    """Figures accumulated chunk by chunk against numpy on the whole arrays: the window RMS
    (21) of each error, each trial's RMS, the peaks, the limit flags and the periodic part."""
    from stepper_sim.analysis.metrics import Figures, periodic_part

    cols = _synthetic_columns()
    n, t = len(cols["t"]), cols["t"]
    fig = Figures((4.0, 8.0), 4.0, periods=periods, label="synthetic")
    step = chunk or n
    for a in range(0, n, step):
        fig.add({k: v[a : a + step] for k, v in cols.items()})
    r = fig.result()
    win = slice(round(4.0 / TS), round(8.0 / TS))  # samples 4 s <= t < 8 s
    q = lambda x: math.sqrt(float(np.mean(x[win] ** 2)))  # noqa: E731
    assert r["rms_e_theta_rad"] == pytest.approx(q(cols["pos.e_theta_rad"]), rel=1e-12)
    assert r["rms_e_theta_true_rad"] == pytest.approx(
        q(cols["true.theta_rad"] - cols["pos.theta_ref_rad"]), rel=1e-12
    )
    assert r["rms_e_id_A"] == pytest.approx(q(cols["cur.e_id_A"]), rel=1e-12)
    assert r["rms_e_iq_A"] == pytest.approx(q(cols["cur.e_iq_A"]), rel=1e-12)
    assert r["samples"] == n and r["simulated_s"] == pytest.approx(10.5)
    assert [tr["trial"] for tr in r["trials"]] == [1, 2]  # whole periods of [0, 10.5] s
    for tr in r["trials"]:
        j = tr["trial"] - 1
        sl = slice(round(j * 4.0 / TS), round((j + 1) * 4.0 / TS))
        assert (tr["t0_s"], tr["t1_s"]) == (4.0 * j, 4.0 * (j + 1))
        expect = math.sqrt(float(np.mean(cols["pos.e_theta_rad"][sl] ** 2)))
        assert tr["rms_e_theta_rad"] == pytest.approx(expect, rel=1e-12)
    ia, ib = cols["true.i_a_A"], cols["true.i_b_A"]
    assert r["max_abs_e_theta_rad"] == np.max(np.abs(cols["pos.e_theta_rad"]))
    assert r["peak_phase_current_A"] == max(np.max(np.abs(ia)), np.max(np.abs(ib)))
    assert r["peak_current_vector_A"] == np.max(np.sqrt(ia**2 + ib**2))
    assert r["peak_phase_voltage_V"] == max(
        np.max(np.abs(cols["true.u_a_V"])), np.max(np.abs(cols["true.u_b_V"]))
    )
    assert r["bus_voltage_limit_hit"] is False and r["supply_current_limit_hit"] is True
    for name, col in (("e_theta_rad", "pos.e_theta_rad"), ("e_iq_A", "cur.e_iq_A")):
        whole = periodic_part(t, cols[col], 4.0, periods)
        assert whole["window_s"] == [0.0, 8.0] and whole["periods"] == 2  # 2 whole periods
        got = r["periodic"][name]
        assert got["window_s"] == whole["window_s"]
        for key in ("rms_total", "rms_periodic", "rms_rest", "rms_harmonics"):
            assert got[key] == pytest.approx(whole[key], rel=1e-12), (name, key)
        np.testing.assert_allclose(got["harmonics"], whole["harmonics"], rtol=1e-9, atol=1e-15)


def test_a_non_finite_sample_shows_in_the_peaks_as_in_numpy():
    """A NaN current or voltage anywhere makes its peaks NaN (numpy's max), in whichever
    chunk it comes; the other peaks keep their values."""
    from stepper_sim.analysis.metrics import Figures

    cols = _synthetic_columns()
    cols["true.i_b_A"] = cols["true.i_b_A"].copy()
    cols["true.i_b_A"][5000] = math.nan
    fig = Figures((4.0, 8.0), 4.0)
    for a in range(0, len(cols["t"]), 4096):
        fig.add({k: v[a : a + 4096] for k, v in cols.items()})
    r = fig.result()
    assert math.isnan(r["peak_phase_current_A"]) and math.isnan(r["peak_current_vector_A"])
    assert r["max_abs_e_theta_rad"] == np.max(np.abs(cols["pos.e_theta_rad"]))


def test_the_last_whole_period_needs_a_sample_after_it():
    """A run of exactly 2 periods' samples (no sample at t = 8 s): one whole period, the
    first, as periodic_part counts them."""
    from stepper_sim.analysis.metrics import Figures, periodic_part

    n = round(8.0 / TS)
    cols = {k: v[:n] for k, v in _synthetic_columns().items()}
    fig = Figures((0.0, 4.0), 4.0, periods=4)
    fig.add(cols)
    r = fig.result()["periodic"]["e_theta_rad"]
    ref = periodic_part(cols["t"], cols["pos.e_theta_rad"], 4.0, 4)
    assert r["periods"] == ref["periods"] == 1 and r["window_s"] == ref["window_s"] == [0.0, 4.0]
    assert r["rms_total"] == pytest.approx(ref["rms_total"], rel=1e-12)


def test_a_window_the_run_does_not_cover_is_refused():
    from stepper_sim.analysis.metrics import Figures, default_window
    from stepper_sim.errors import BagError

    cols = _synthetic_columns(n=round(2.0 / TS) + 1)
    fig = Figures((32.0, 36.0), 4.0, label="short")
    fig.add(cols)
    with pytest.raises(BagError, match=r"short: run covers \[0, 2\] s, too short"):
        fig.result()
    assert default_window(36.0, 4.0) == ((32.0, 36.0), "")
    assert default_window(10.0, 4.0)[0] == (4.0, 8.0)
    assert default_window(2.0, 4.0)[0] == (0.0, 2.0) and "whole run" in default_window(2.0, 4.0)[1]


def test_an_empty_run_has_no_figures():
    from stepper_sim.analysis.metrics import Figures
    from stepper_sim.errors import BagError

    with pytest.raises(BagError, match="run covers"):
        Figures((0.0, 1.0), 4.0).result()


def test_analyze_of_a_bag_is_the_analysis_of_its_columns(tmp_path):
    """analyze() streams the bag: the figures of its columns in one piece, the set's T* read
    from the bag; a window past its end is refused before the bag is read."""
    from stepper_sim.analysis.metrics import analyze, analyze_arrays
    from stepper_sim.errors import BagError

    params = load_run(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml")
    params["position_controller"]["period_s"] = 0.25  # the bag's own T*, not the default
    run_engine(params, 1.0, bag=tmp_path / "bag", run_info={"stepper.params": json.dumps(params)})
    r = analyze(tmp_path / "bag", (0.25, 0.75), periods=2)
    ref = analyze_arrays(load_columns(tmp_path / "bag"), (0.25, 0.75), 0.25, periods=2)
    assert r["period_s"] == 0.25 and len(r["trials"]) == 4 and "note" not in r
    for key in ("rms_e_theta_rad", "rms_e_iq_A", "peak_phase_current_A", "samples"):
        assert r[key] == ref[key], key
    assert r["periodic"]["e_theta_rad"] == ref["periodic"]["e_theta_rad"]
    assert analyze(tmp_path / "bag")["note"].startswith("the run covers [0, 1] s")
    with pytest.raises(
        BagError, match=r"covers \[0, 1\] s, too short for the window \[0.5, 2\] s"
    ):
        analyze(tmp_path / "bag", (0.5, 2.0))  # the bag's length, not [0, 0] (unread)


def test_the_pi_laws_are_forward_euler_integrals_of_the_errors():
    """q_k = -k_i Ts sum_{j<k} e_j (the value at t_k uses data up to t_k-1), dq_k/dt = -k_i e_k,
    for the position loop's integral on e_omega and both current loops'; the defaults are
    those of config/pi_baseline.yaml, and a negative gain is refused."""
    from stepper_control.laws import CURRENT_LAWS, POSITION_LAWS
    from stepper_interfaces.params import ParameterError

    rng = np.random.default_rng(3)
    e = rng.normal(size=(50, 3))
    vp = validate_section("position_controller", {"algorithm": "pi", "ki_omega": 7.0})
    vc = validate_section("current_controller", {"algorithm": "pi", "ki_d": 300.0, "ki_q": 500.0})
    pl, cl = POSITION_LAWS["pi"], CURRENT_LAWS["pi"]
    (lp, lps), (lc, lcs) = pl.build(vp, TS), cl.build(vc, TS)
    for k in range(50):
        before = e[:k].sum(axis=0)
        q, dq = pl.step(lp, lps, k, k * TS, 0.1, e[k, 0], 0.0, 0.0)
        assert q == pytest.approx(-7.0 * TS * before[0], rel=1e-12, abs=1e-15)
        assert dq == pytest.approx(-7.0 * e[k, 0], rel=1e-15)
        qd, qq = cl.step(lc, lcs, k, k * TS, e[k, 1], e[k, 2], 0.0, 0.0, 0.0, 0.0, 0.0)
        assert qd == pytest.approx(-300.0 * TS * before[1], rel=1e-12, abs=1e-15)
        assert qq == pytest.approx(-500.0 * TS * before[2], rel=1e-12, abs=1e-15)
    assert len(lps.q) == 1 and len(lcs.q) == 2
    assert validate_section("position_controller", {"algorithm": "pi"})["ki_omega"] == 20.0
    v = validate_section("current_controller", {"algorithm": "pi"})
    assert (v["ki_d"], v["ki_q"]) == (1000.0, 1000.0)
    for node, name in (("position_controller", "ki_omega"), ("current_controller", "ki_q")):
        assert validate_section(node, {"algorithm": "pi", name: 0.0})[name] == 0.0
        with pytest.raises(ParameterError, match=name):
            validate_section(node, {"algorithm": "pi", name: -1e-3})


def test_the_figures_by_default_and_at_the_edges_of_the_window(tmp_path):
    """analyze_arrays takes the paper's window [32, 36] s and T* = 4 s unless told, and
    reports the harmonics k = 0..20; a window is covered when the run reaches its end (a
    run whose last sample is one step short is refused, in memory and from a bag)."""
    from stepper_sim.analysis.metrics import HARMONICS, analyze, analyze_arrays
    from stepper_sim.errors import BagError

    cols = _synthetic_columns(n=144001)  # 0 .. 36 s inclusive
    r = analyze_arrays(cols)
    assert r["window_s"] == [32.0, 36.0] and r["period_s"] == 4.0 and len(r["trials"]) == 9
    assert len(r["periodic"]["e_theta_rad"]["harmonics"]) == HARMONICS + 1 == 21
    with pytest.raises(BagError, match="too short for the window"):
        analyze_arrays({k: v[:-1] for k, v in cols.items()})  # last sample at 35.99975 s
    params = load_run(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml")
    run_engine(params, 1.0, bag=tmp_path / "bag")
    assert analyze(tmp_path / "bag", (0.5, 1.0))["window_s"] == [0.5, 1.0]
    with pytest.raises(BagError, match="too short for the window"):
        analyze(tmp_path / "bag", (0.5, 1.5))
