"""The Profibus-DP timing model against published figures and against its own event simulation.

Expected values and where they come from:

* the estimate T_BC ~ (380 + 300 slaves + 11 bytes) t_bit + 75 us and its two
  worked examples (20 slaves, 80 bytes, 1.5 Mbit/s -> 4917 us; 4 slaves,
  46 bytes, 3 Mbit/s -> 0.77 ms, and the 2.2 Mbit/s that example needs),
  the detailed message cycle T_SYN + 2 SD2 + T_SDR + T_ID1 = 300 + 11 bytes
  t_bit, and the table of default bus times per baud rate: J. Felser,
  PROFIBUS Manual, "Estimation formula", "Calculation for single masters"
  and "Time ratios" (typed in here from the manual, not from the code);
* the paper's measured delay distribution (Pizá et al., IEEE TCST, Table I:
  d = 1, 2, 3 with 8.21 %, 72.3 %, 19.49 % over 1.5 million samples);
* the closed form against the event simulation, two independent
  computations of one model (module docstrings of network/delays.py and
  network/events.py): binomial bounds on the simulated shares, and exact
  agreement of the simulated FREEZE -> UNSYNC times with the closed form's atoms.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from maglevctl.domain.errors import SpecError
from maglevctl.domain.spec import PlantSpec
from maglevctl.io.specs import load_spec, validate_spec
from maglevctl.domain.spec.model import PROFIBUS_BAUD_RATES, Profibus, profibus_defaults
from maglevctl.network.delays import delay_model, ticks_after
from maglevctl.network.events import bus_simulator
from maglevctl.network.grid import design_grid
from maglevctl.network.profibus import bus_timing, estimate_bus_cycle, message_cycle_bits, minimum_baud
from tests.conftest import PLANTS

#: The manual prints 4917 us, computing with t_bit rounded to 0.667 us; the
#: exact t_bit gives 4915 us: 0.05 % apart.
EXAMPLE_1_REL_TOL = 1e-3
#: The manual prints 0.77 ms: half its last digit.
EXAMPLE_2_ABS_TOL_S = 5e-6
#: The estimate's stated accuracy above 500 kbit/s.
ESTIMATE_ACCURACY = 0.10
#: Bus cycles from which the stated accuracy holds at every rate above
#: 500 kbit/s: the estimate lumps token and GAP into 380 t_bit + 75 us, up to
#: 82 us less than their detailed sum (at 1.5 Mbit/s: 615 against 492.5
#: t_bit), which is 10 % of 0.82 ms.
ESTIMATE_VALID_FROM_S = 0.85e-3
#: Table I against the model of plants/triple_maglev_profibus.yaml, per delay:
#: the master cycle there is stated to two digits (4.6 +- 3.5 ms), which moves
#: each share by up to ~0.5 percentage point.
TABLE_I_ABS_TOL = 0.01
#: Event simulation against the closed form: 5 standard errors of a binomial
#: share (a false alarm once in ~3 million runs per delay).
BINOMIAL_SIGMAS = 5.0
#: Simulated FREEZE -> UNSYNC times against the closed form's atoms [s]:
#: sums of ~100 bit times in floating point, each ~1e-6 s, rounding ~1e-18.
TIME_ATOL_S = 1e-12

TABLE_I = {1: 0.0821, 2: 0.723, 3: 0.1949}

#: Felser, "Time ratios": T_QUI, T_SET, min T_SDR, max T_SDR, T_SL per rate column.
PUBLISHED_DEFAULTS = {
    187_500: (0, 1, 11, 60, 100),
    500_000: (0, 1, 11, 100, 200),
    1_500_000: (0, 1, 11, 150, 300),
    3_000_000: (3, 4, 11, 250, 400),
    6_000_000: (6, 8, 11, 450, 600),
    12_000_000: (9, 16, 11, 800, 1000),
}

#: Felser's "more comprehensive example": (address, input bytes, output bytes).
EXAMPLE_2_SLAVES = [(2, 3, 3), (3, 5, 0), (4, 10, 20), (5, 0, 5)]


def _profibus(baud: int, slaves: list[tuple[int, int]], cycle: float = 0.0, spread: float = 0.0, **bus) -> Profibus:
    return Profibus(baud=baud, slaves=[{"name": f"s{i}", "inputs": a, "outputs": b} for i, (a, b) in enumerate(slaves)],
                    master={"cycle": cycle, "spread": spread}, bus=bus)


# ---------------------------------------------------------------- the bus


def test_estimate_worked_example_20_slaves():
    assert estimate_bus_cycle(20, 80, 1_500_000) == pytest.approx(4917e-6, rel=EXAMPLE_1_REL_TOL)


def test_estimate_worked_example_4_slaves_and_its_bit_rate():
    total = sum(i + o for _, i, o in EXAMPLE_2_SLAVES)
    assert total == 46
    assert estimate_bus_cycle(4, total, 3_000_000) == pytest.approx(0.77e-3, abs=EXAMPLE_2_ABS_TOL_S)
    needed, chosen = minimum_baud(4, total, 1e-3)
    assert 2.2e6 <= needed < 2.3e6  # the manual: "2.2 MBit/s" (2086 / 925 us = 2.255 Mbit/s, truncated)
    assert chosen == 3_000_000


def test_detailed_message_cycle_is_300_plus_11_bytes():
    # The manual's derivation: 33 + 2 (11 bytes + 99) + 32 + 37 = 300 + 11 bytes.
    for inputs, outputs in [(0, 0), (1, 0), (8, 4), (32, 32), (244, 244)]:
        assert message_cycle_bits(inputs, outputs, t_syn=33, tsdr=32, t_id1=37) == 300 + 11 * (inputs + outputs)
    # and with the defaults of every rate (T_SYN, T_ID1 and the slave's T_SDR do not depend on it)
    for baud in PROFIBUS_BAUD_RATES:
        b = bus_timing(_profibus(baud, [(8, 4)]))
        assert b.message_cycles[0].bits == 300 + 11 * 12


@pytest.mark.parametrize("baud", PROFIBUS_BAUD_RATES)
def test_default_bus_parameters_are_the_published_table(baud):
    column = min(b for b in PUBLISHED_DEFAULTS if b >= baud)
    t_qui, t_set, min_tsdr, max_tsdr, t_sl = PUBLISHED_DEFAULTS[column]
    got = profibus_defaults(baud)
    assert (got["t_qui"], got["t_set"], got["min_tsdr"], got["max_tsdr"], got["slot_time"]) == \
        (t_qui, t_set, min_tsdr, max_tsdr, t_sl)
    assert got["t_syn"] == 33 and got["t_id1"] == 37 and got["t_id2"] == max_tsdr


def test_detailed_bus_cycle_of_the_worked_examples_within_the_estimates_accuracy():
    # Felser's single-master calculation: token (T_SYN + SD4 + T_ID2), GAP (T_SYN + SD1 + T_SL), message cycles.
    one = bus_timing(_profibus(1_500_000, [(2, 2)] * 20))
    assert one.total_bytes == 80
    assert one.token_bits == 33 + 33 + 150 and one.gap_bits == 33 + 66 + 300
    assert one.cycle_bits == 216 + 399 + 20 * 300 + 11 * 80
    assert abs(one.cycle_s / one.estimate_s - 1) <= ESTIMATE_ACCURACY
    two = bus_timing(_profibus(3_000_000, [(i, o) for _, i, o in EXAMPLE_2_SLAVES]))
    assert two.cycle_bits == (33 + 33 + 250) + (33 + 66 + 400) + 4 * 300 + 11 * 46
    assert abs(two.cycle_s / two.estimate_s - 1) <= ESTIMATE_ACCURACY


def test_detailed_bus_cycle_within_10_percent_of_the_estimate_above_500_kbit():
    checked = 0
    for baud in (1_500_000, 3_000_000, 6_000_000, 12_000_000):
        for slaves in (1, 2, 3, 4, 8, 16, 32, 64, 125):
            for per_slave in (0, 2, 8, 32, 64):
                b = bus_timing(_profibus(baud, [(per_slave // 2, per_slave - per_slave // 2)] * slaves))
                if b.estimate_s < ESTIMATE_VALID_FROM_S:
                    continue
                checked += 1
                assert abs(b.cycle_s / b.estimate_s - 1) <= ESTIMATE_ACCURACY, (baud, slaves, per_slave)
    assert checked > 60


def test_estimate_misses_small_fast_networks_as_documented():
    # docs/bus.md, limits: one slave at 12 Mbit/s, the fixed token and GAP terms dominate.
    b = bus_timing(_profibus(12_000_000, [(1, 1)]))
    assert b.cycle_s / b.estimate_s - 1 > ESTIMATE_ACCURACY


def test_rig_bus_is_about_a_millisecond():
    spec = load_spec(PLANTS / "triple_maglev_profibus.yaml")
    b = bus_timing(spec.network.profibus)
    assert b.n_slaves == 3
    # docs/bus.md: three slaves with a few bytes each put about 1 ms on the bus at 1.5 Mbit/s (both formulas).
    assert 0.9e-3 < b.estimate_s < 1.4e-3 and 0.9e-3 < b.cycle_s < 1.4e-3


# ---------------------------------------------------------------- the delay


def test_rig_reproduces_table_I_and_says_the_master_dominates():
    spec = load_spec(PLANTS / "triple_maglev_profibus.yaml")
    model = delay_model(spec.network.profibus, spec.sampling.T0)
    assert set(model.distribution) == set(TABLE_I)
    for d, p in TABLE_I.items():
        assert model.distribution[d] == pytest.approx(p, abs=TABLE_I_ABS_TOL)
    assert math.fsum(model.probabilities) == pytest.approx(1.0, abs=1e-12)
    assert model.N_min == 4 == spec.sampling.N
    assert model.dominant == "master"
    assert model.bus_only_delays == (1,)  # the bus alone: every r applied at the first tick
    assert math.fsum(t.mean_s for t in model.terms) == pytest.approx(model.mean_delay_s, rel=1e-12)


def test_closed_form_by_hand_for_a_deterministic_master():
    # 500 kbit/s, one slave with 1 in / 1 out byte, master 2.0 ms exactly, T0 = 1 ms.
    p = _profibus(500_000, [(1, 1)], cycle=2.0e-3)
    t_bit = 2e-6
    mc = 33 + 99 + 11 + 32 + 99 + 11 + 37
    tok, gap = 33 + 33 + 100, 33 + 66 + 200
    T_BC = (mc + tok + gap) * t_bit
    T_GC = (33 + 121 + 22 + 100) * t_bit
    # the outputs are written 2 ms after the inputs; they wait for m whole cycles after the FREEZE cycle
    m = math.ceil((2.0e-3 - (tok + gap) * t_bit) / T_BC)
    D = 2 * (T_GC + T_BC) + m * T_BC
    model = delay_model(p, 1e-3)
    assert len(model.atoms) == 1
    assert model.atoms[0].D == pytest.approx(D, abs=TIME_ATOL_S)
    assert model.distribution == {math.ceil(D / 1e-3): 1.0}


@pytest.mark.parametrize("case", [
    # the rig: spread much wider than a bus cycle
    dict(baud=1_500_000, slaves=[(8, 4)] * 3, cycle=4.6e-3, spread=3.5e-3, T0=5e-3, N=4),
    # spread below one bus cycle (3 ms): the phase of the bus against the write matters
    dict(baud=1_500_000, slaves=[(16, 16)] * 6, cycle=3.3e-3, spread=0.4e-3, T0=2e-3, N=8),
    # a fast bus against a slow clock
    dict(baud=12_000_000, slaves=[(4, 4)] * 10, cycle=9e-3, spread=6e-3, T0=1e-3, N=20),
])
def test_event_simulation_agrees_with_the_closed_form(case):
    pb = _profibus(case["baud"], case["slaves"], case["cycle"], case["spread"])
    model = delay_model(pb, case["T0"])
    assert case["N"] >= model.N_min and len(model.distribution) > 1
    periods = 20_000
    ev = bus_simulator(pb, case["T0"], case["N"]).run(np.random.default_rng(12345), periods)
    # every simulated FREEZE -> UNSYNC time is one of the closed form's atoms, with its delay
    atoms = np.array([a.D for a in model.atoms])
    nearest = np.abs(ev.freeze_to_unsync[:, None] - atoms[None, :]).argmin(axis=1)
    assert np.max(np.abs(ev.freeze_to_unsync - atoms[nearest])) < TIME_ATOL_S
    assert np.array_equal(ev.delays, np.array([model.atoms[i].delays[0][0] for i in nearest]))
    # and the shares agree within binomial bounds
    for d, p in model.distribution.items():
        share = float(np.mean(ev.delays == d))
        sigma = math.sqrt(p * (1 - p) / periods)
        assert abs(share - p) <= BINOMIAL_SIGMAS * sigma + 1.0 / periods, (d, share, p)
    assert set(np.unique(ev.delays)) <= set(model.distribution)
    # the FREEZE goes out at the first bus cycle after the master asks: never more than a cycle and a telegram late
    assert ev.freeze_lag.min() >= 0
    assert ev.freeze_lag.max() <= model.bus.cycle_s + model.bus.global_control_with_idle_s + TIME_ATOL_S


def test_free_running_slave_clocks_closed_form_and_event_simulation():
    # A deterministic master: one FREEZE -> UNSYNC time D; a uniform clock phase phi in [0, T0) before the
    # FREEZE gives ceil(D / T0) with probability ceil(D / T0) - D / T0, and one tick more otherwise.
    fixed = _profibus(1_500_000, [(8, 4)] * 3, cycle=4.6e-3).model_copy(update={"slave_clock": "free"})
    model = delay_model(fixed, 5e-3)
    D = model.atoms[0].D
    k = math.ceil(D / 5e-3)
    assert model.distribution == pytest.approx({k: k - D / 5e-3, k + 1: 1 - (k - D / 5e-3)}, abs=1e-12)
    # The rig's master with free clocks: 100 ppm of drift over 20 000 periods of 20 ms sweeps the phase
    # through exactly 8 T0, so the simulated phases cover [0, T0) evenly.
    pb = _profibus(1_500_000, [(8, 4)] * 3, 4.6e-3, 3.5e-3).model_copy(update={"slave_clock": "free",
                                                                             "clock_drift": 1e-4})
    model = delay_model(pb, 5e-3)
    periods = 20_000
    ev = bus_simulator(pb, 5e-3, model.N_min).run(np.random.default_rng(99), periods)
    assert set(np.unique(ev.delays)) <= set(model.distribution)
    for d, p in model.distribution.items():
        share = float(np.mean(ev.delays == d))
        sigma = math.sqrt(p * (1 - p) / periods)
        assert abs(share - p) <= BINOMIAL_SIGMAS * sigma + 1.0 / periods, (d, share, p)
    # the same master as the rig's: each delay spreads over two ticks and d = 4 appears (N = 5 needed)
    assert max(model.distribution) == 4 and model.N_min == 5


def test_event_simulation_is_reproducible_from_its_generator():
    pb = _profibus(1_500_000, [(8, 4)] * 3, 4.6e-3, 3.5e-3)
    sim = bus_simulator(pb, 5e-3, 4)
    a = sim.draw(np.random.default_rng(7), 300)
    b = sim.draw(np.random.default_rng(7), 300)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, sim.draw(np.random.default_rng(8), 300))


def test_too_short_a_period_lets_the_freeze_fall_behind():
    # N below N_min: after a long period the next FREEZE waits for the previous UNSYNC cycle, later than
    # the one bus cycle (and a telegram) it waits for otherwise.
    pb = _profibus(1_500_000, [(16, 16)] * 6, 3.3e-3, 0.4e-3)
    model = delay_model(pb, 2e-3)
    bound = model.bus.cycle_s + model.bus.global_control_with_idle_s + TIME_ATOL_S
    late = bus_simulator(pb, 2e-3, model.N_min - 1).run(np.random.default_rng(0), 200)
    assert late.freeze_lag.max() > bound
    ok = bus_simulator(pb, 2e-3, model.N_min).run(np.random.default_rng(0), 200)
    assert ok.freeze_lag.max() <= bound


def test_ticks_after():
    assert ticks_after(1e-6, 5e-3) == 1
    assert ticks_after(5e-3, 5e-3) == 1  # an UNSYNC on a tick is applied at that tick
    assert ticks_after(5e-3 + 1e-6, 5e-3) == 2


# ---------------------------------------------------------------- the spec and the design grid


BASE_TEXT = (PLANTS / "triple_maglev_profibus.yaml").read_text()


def _spec_data():
    import yaml

    return yaml.safe_load(BASE_TEXT)


def test_design_grid_from_the_model_when_nothing_is_measured():
    spec = load_spec(PLANTS / "triple_maglev_profibus.yaml")
    grid = design_grid(spec)
    model = delay_model(spec.network.profibus, spec.sampling.T0)
    assert grid.source == "profibus"
    assert grid.delays == (1, 2, 3) and grid.probabilities == model.probabilities


def test_measured_delays_win_over_the_model():
    data = _spec_data()
    data["network"]["delays"] = [3, 1, 2]
    data["network"]["probabilities"] = [0.1949, 0.0821, 0.723]
    grid = design_grid(validate_spec(data))
    assert grid.source == "measured"
    assert grid.delays == (1, 2, 3) and grid.probabilities == (0.0821, 0.723, 0.1949)


def test_model_delays_beyond_N_are_refused_naming_the_smallest_N():
    data = _spec_data()
    data["network"]["profibus"]["master"] = {"cycle": 0.012, "spread": 0.002}
    spec = PlantSpec.model_validate(data)  # the model alone: validate_spec checks the bus model too
    N_min = delay_model(spec.network.profibus, spec.sampling.T0).N_min
    assert N_min > 4
    with pytest.raises(SpecError, match=rf"^network.profibus: .* sampling.N must be at least {N_min}$"):
        design_grid(spec)
    # ... and loading the spec refuses it already, so `check` does (Hardening II).
    with pytest.raises(SpecError, match=rf"^network.profibus: .* sampling.N must be at least {N_min}$"):
        validate_spec(data)


@pytest.mark.parametrize("mutate,message", [
    (lambda n: n["profibus"].update(baud=1_000_000), "network.profibus.baud: 1000000 bit/s is not a Profibus-DP rate"),
    (lambda n: n["profibus"]["master"].update(spread=0.01), "network.profibus.master.spread: must not exceed cycle"),
    (lambda n: n["profibus"].update(bus={"min_tsdr": 200}), "network.profibus.bus.min_tsdr: 200 exceeds max_tsdr 150"),
    (lambda n: n["profibus"].update(bus={"slot_time": 100}), "network.profibus.bus.slot_time: 100 must exceed max_tsdr 150"),
    (lambda n: n["profibus"].update(bus={"t_id2": 20}), "network.profibus.bus.t_id2: 20 must be at least max_tsdr 150"),
    (lambda n: n["profibus"]["slaves"][1].update(tsdr=5), "network.profibus.slaves[1].tsdr: 5 outside min_tsdr..max_tsdr"),
    (lambda n: n["profibus"]["slaves"][2].update(name="maglev1"),
     "network.profibus.slaves[2].name: duplicate slave name 'maglev1'"),
    (lambda n: n.pop("profibus"), "network: give the measured delays, or a profibus configuration to model them"),
    (lambda n: n.update(probabilities=[0.5, 0.5]), "network.probabilities: given without delays"),
    (lambda n: n["profibus"].update(bogus=1), "network.profibus.bogus: unknown key"),
])
def test_bad_profibus_section_names_the_field(mutate, message):
    data = _spec_data()
    mutate(data["network"])
    with pytest.raises(SpecError) as err:
        validate_spec(data)
    assert str(err.value).startswith(message), str(err.value)
