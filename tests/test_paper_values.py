"""The paper's printed values evaluated on our models (maglevctl.report.paper), against independent
constructions: python-control's own feedback loops, a step-by-step simulation of the dual-rate loop,
scipy's chi-square test."""

from __future__ import annotations

import math
from pathlib import Path

import control
import numpy as np
import pytest
import yaml

from maglevctl.report import paper as pv

ROOT = Path(__file__).resolve().parents[1]
VALUES = {it["id"]: it for it in yaml.safe_load((ROOT / "plants" / "reference" / "paper_values.yaml").read_text())["items"]}


def test_printed_values_are_complete():
    """The printed values the reproduction rows need are in the values file, none of them null."""
    for key in ("local_constant", "local_integral", "remote_gain", "delay_statistics", "remote_only",
                "sampling_sensitivity", "preliminary", "experiment_1", "experiment_2", "experiment_3", "experiment_4"):
        assert key in VALUES
        assert all(v is not None for v in VALUES[key]["printed"].values()), key
    F = np.asarray(VALUES["remote_gain"]["printed"]["F"])
    assert F.shape == (3, 21)
    counts = VALUES["delay_statistics"]["printed"]["counts"]
    assert sum(counts.values()) == VALUES["delay_statistics"]["printed"]["samples"]
    text = (ROOT / "plants" / "reference" / "paper_values.yaml").read_text()
    assert "not available" not in text and "unavailable" not in text


def test_printed_transfer_function_round_trip():
    printed = VALUES["local_constant"]["printed"]
    num, den = pv.printed_tf(printed)
    assert num[0] == pytest.approx(printed["gain"])
    assert np.sort_complex(np.roots(num)) == pytest.approx(np.sort_complex(pv.roots(printed["zeros"])), abs=1e-9)
    gain, zs, ps = pv.zpk_of(pv.canonical(num, den), 0.005)
    assert gain == pytest.approx(printed["gain"])
    assert np.sort_complex(ps) == pytest.approx(np.sort_complex(pv.roots(printed["poles"])), abs=1e-9)


def test_sign_of_the_printed_controller_against_python_control(triple_spec):
    """rho with v = -G_R e (and +G_R e) equals the pole modulus of python-control's feedback loop."""
    from maglevctl.local.design import actuator_discrete_model

    spec = triple_spec
    printed = VALUES["local_constant"]["printed"]
    num, den = pv.printed_tf(printed)
    checks = pv.sign_checks(spec, printed)
    for i, chk in enumerate(checks):
        G = control.ss2tf(actuator_discrete_model(spec, i))
        K = control.tf(num, den, 0.005)
        for s, rho in ((-1, chk.rho_minus), (1, chk.rho_plus)):
            poles = control.poles(control.feedback(s * K * G, 1))
            assert max(abs(poles)) == pytest.approx(rho, rel=1e-6)
    assert pv.stabilising_sign(checks) == -1
    # (31) cancels maglev 1's stable poles 0.878 and 0.641 (two printed digits).
    assert [c.zeros_matched for c in checks] == [2, 1, 1]


def _period_map(A0, B0, N, d, F):
    """The dual-rate loop's map over one period, by simulating its N fast steps on each unit vector:
    r_new = -F Psi at the FREEZE, the old reference held for d steps, then the new one."""
    n_chi, n = B0.shape
    M = np.zeros((n_chi + n, n_chi + n))
    for j in range(n_chi + n):
        psi = np.zeros(n_chi + n)
        psi[j] = 1.0
        chi, r_old = psi[:n_chi].copy(), psi[n_chi:].copy()
        r_new = -F @ psi
        for k in range(N):
            chi = A0 @ chi + B0 @ (r_old if k < d else r_new)
        M[:, j] = np.concatenate([chi, r_new])
    return M


def _design_stand_in(spec):
    """Our local controllers and a seeded 3 x 21 gain: what remote_gain_check reads of a design (its
    /local, /remote/F and delays); the checks below hold for any gain."""
    from types import SimpleNamespace

    from maglevctl.local.design import design_local_controllers, to_local_controller

    local = tuple(to_local_controller(a.name, s, spec) for a, s in zip(spec.actuators, design_local_controllers(spec)))
    F = np.random.default_rng(3).normal(size=(3, 21))
    return SimpleNamespace(local=local, remote=SimpleNamespace(F=F, delays=(1, 2, 3)))


def test_printed_remote_gain_against_a_step_by_step_simulation(triple_spec):
    """The spectral radii of the printed (33) on our lifted model equal those of the simulated period map."""
    from maglevctl.local.closed_loop import local_closed_loop
    from maglevctl.plant.model import discretise, platform_matrices

    spec = triple_spec
    design = _design_stand_in(spec)
    chk = pv.remote_gain_check(spec, design, VALUES["local_constant"]["printed"], VALUES["remote_gain"]["printed"], -1)
    m = platform_matrices(spec)
    sysd = discretise(control.ss(m.A, m.B, m.C, 0), spec.sampling.T0)
    num, den = pv.printed_tf(VALUES["local_constant"]["printed"])
    loop = local_closed_loop(sysd.A, sysd.B, sysd.C, [pv.canonical(num, den, -1.0)] * 3)
    F = pv.printed_gain_matrix(VALUES["remote_gain"]["printed"], pv.PLANT_READINGS[pv.MAIN_READING], chk.gain_sign)
    for d, rho in chk.rho.items():
        M = _period_map(loop.A0, loop.B0, spec.sampling.N, d, F)
        assert max(abs(np.linalg.eigvals(M))) == pytest.approx(rho, rel=1e-8)
    assert chk.rho_any_best > 1  # the printed gain stabilises our model in no reading
    # A gain in canonical coordinates of our controllers: the same closed loop (a similarity), so the same radii.
    ours = [(c.A, c.B, c.C, c.D) for c in design.local]
    can = []
    for c in ours:
        nn, dd = __import__("scipy").signal.ss2tf(*c)
        can.append(pv.canonical(nn[0], dd))
    loop_o = local_closed_loop(sysd.A, sysd.B, sysd.C, ours)
    loop_c = local_closed_loop(sysd.A, sysd.B, sysd.C, can)
    Fo = np.asarray(design.remote.F)
    from scipy.linalg import block_diag

    Tinv = block_diag(np.eye(9), *[np.linalg.inv(pv._to_canonical(c)) for c in ours], np.eye(3))
    for d in design.remote.delays:
        r1 = max(abs(np.linalg.eigvals(_period_map(loop_o.A0, loop_o.B0, 4, int(d), Fo))))
        r2 = max(abs(np.linalg.eigvals(_period_map(loop_c.A0, loop_c.B0, 4, int(d), Fo @ Tinv))))
        assert r2 == pytest.approx(r1, rel=1e-7)


def test_delay_table_distance_against_scipy():
    from scipy.stats import chisquare

    from maglevctl.io.specs import load_spec_file

    item = VALUES["delay_statistics"]
    spec = load_spec_file((ROOT / "plants" / "reference" / item["whatif_spec"]).resolve()).spec
    counts = {int(k): v for k, v in item["printed"]["counts"].items()}
    chk = pv.delay_table_check(spec, counts)
    total = sum(counts.values())
    ks = sorted(counts)
    assert sum(chk.model.values()) == pytest.approx(1.0)
    tv = 0.5 * sum(abs(counts[k] / total - chk.model.get(k, 0.0)) for k in ks)
    assert chk.tv == pytest.approx(tv)
    stat = chisquare([counts[k] for k in ks], [total * chk.model[k] for k in ks]).statistic
    assert chk.chi2 == pytest.approx(stat, rel=1e-9)
    assert chk.dof == 2


def test_table_I_cannot_be_reached_at_the_papers_rate():
    """At 187.5 kbit/s with the paper's two nodes the bus alone gives d = 3 every period: the total variation
    to Table I is then 1 - P(d = 3) by hand, and a calibration of the extra term finds nothing better."""
    from maglevctl.io.specs import load_spec_file
    from maglevctl.network.calibrate import calibrate_master

    item = VALUES["delay_statistics"]
    spec = load_spec_file((ROOT / "plants" / "reference" / item["bus_spec"]).resolve()).spec
    assert spec.network.profibus.baud == 187_500 and len(spec.network.profibus.slaves) == 1
    counts = {int(k): v for k, v in item["printed"]["counts"].items()}
    chk = pv.delay_table_check(spec, counts)
    assert chk.model == {3: 1.0} and chk.bus_only == (3,)
    assert chk.tv == pytest.approx(1 - counts[3] / sum(counts.values()))
    assert chk.chi2 == math.inf
    assert chk.D_min > 0.005  # FREEZE -> UNSYNC longer than Table I's shortest delay
    for doc in ("bus.md", "method.md"):  # the docs state this build's figures
        text = (ROOT / "docs" / doc).read_text()
        assert f"about {chk.D_min * 1e3:.1f} ms" in text and f"about {chk.cycle_s * 1e3:.0f} ms" in text, doc
    shares = {k: v / sum(counts.values()) for k, v in counts.items()}
    cal = calibrate_master(spec.network.profibus, spec.sampling.T0, shares, step=1e-3)
    assert cal.tv == pytest.approx(chk.tv) and cal.cycle == 0.0


def test_calibration_of_the_what_if_reaches_table_I():
    """The 1.5 Mbit/s what-if: a calibration on a 0.25 ms grid finds a master term within 2.5 points of Table I."""
    from maglevctl.io.specs import load_spec_file
    from maglevctl.network.calibrate import calibrate_master, total_variation
    from maglevctl.network.delays import delay_model

    spec = load_spec_file((ROOT / "plants" / "reference" / VALUES["delay_statistics"]["whatif_spec"]).resolve()).spec
    shares = VALUES["delay_statistics"]["printed"]["shares"]
    cal = calibrate_master(spec.network.profibus, spec.sampling.T0, shares, step=2.5e-4, cycle_max=0.008)
    assert cal.tv < 0.025  # against 91.8 points for the bus alone
    pb = spec.network.profibus
    got = delay_model(pb.model_copy(update={"master": pb.master.model_copy(update={"cycle": cal.cycle,
                                                                                   "spread": cal.spread})}), 0.005)
    assert total_variation(shares, got.distribution) == pytest.approx(cal.tv)


def test_period_checks_of_fig8(triple_spec):
    """Designs at 5 and 20 ms: nominally stable, and the peak of |K/(1+KG)| is the grid's maximum of
    python-control's own closed loop K / (1 + K G)."""
    from maglevctl.local.design import actuator_discrete_model

    spec = triple_spec
    peaks = []
    for T in (0.005, 0.020):
        c = pv.period_check(spec, 0, T)
        peaks.append(c.ks_peak)
        assert c.rho < 1
        assert c.additive_margin == pytest.approx(1 / c.ks_peak)
        G = actuator_discrete_model(spec, 0, T)
        assert c.freq_hz[-1] == pytest.approx(1 / (2 * T), rel=1e-6)
        # K S evaluated from the two transfer functions' values, not from a feedback interconnection.
        Kz = control.ss(*c.controller, T)
        idx = [0, len(c.freq_hz) // 2, int(np.argmax(c.ks))]
        z = np.exp(1j * 2 * math.pi * c.freq_hz[idx] * T)
        k = np.array([complex(Kz(zz)) for zz in z])
        g = np.array([complex(G(zz)) for zz in z])
        assert np.abs(k / (1 + k * g)) == pytest.approx(c.ks[idx], rel=1e-8)
    assert peaks[1] > peaks[0]  # Fig. 8: larger at the longer period
