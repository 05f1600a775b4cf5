"""``maglevctl bus``: the Profibus-DP timing model of a spec's ``network.profibus`` (docs/bus.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl import api
from maglevctl.cli._common import echo_json, run
from maglevctl.domain.text import shown_all

def bus(
    plant: Path = typer.Argument(..., help="Plant spec (YAML) with a network.profibus section."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary instead of text."),
) -> None:
    """Bus timing and the controller's delays from a Profibus-DP configuration.

    Prints each slave's message cycle, the token, GAP and bus cycle times, the
    distribution of the delay from FREEZE to the application of r in units of
    T0, the smallest N whose period exceeds the largest delay, the delay grid
    and probabilities to design with, which term dominates the delay, and,
    when the spec also gives measured delays, how the two compare.
    """

    def body() -> None:
        summary = api.bus(plant)
        if json_out:
            echo_json(summary)
        else:
            print_bus(summary)

    run(body)


def _rate(baud: int) -> str:
    return f"{baud / 1e6:g} Mbit/s" if baud >= 1_000_000 else f"{baud / 1e3:g} kbit/s"


def print_bus(s: dict[str, Any]) -> None:
    """The text form of :func:`maglevctl.api.bus`."""
    s = shown_all(s)  # names and paths from the input, non-printables escaped
    def ms(x: float) -> str:
        return f"{x * 1e3:.3f} ms"

    p = s["parameters_bits"]
    n_bytes = sum(sl["inputs"] + sl["outputs"] for sl in s["slaves"])
    typer.echo(f"bus of {s['plant']}: Profibus-DP at {_rate(s['baud'])} (t_bit {s['t_bit_s'] * 1e6:.4g} us), "
               f"{len(s['slaves'])} slave(s), {n_bytes} bytes of I/O")
    typer.echo(f"bus parameters [t_bit]: T_SYN {p['t_syn']}, min T_SDR {p['min_tsdr']}, max T_SDR {p['max_tsdr']}, "
               f"T_SL {p['slot_time']}, T_ID1 {p['t_id1']}, T_ID2 {p['t_id2']}, slave T_SDR {p['tsdr']}"
               + (f" (defaults at this rate: {', '.join(s['defaulted'])})" if s["defaulted"] else ""))
    typer.echo("message cycles (T_SYN + request + T_SDR + response + T_ID1):")
    for sl in s["slaves"]:
        typer.echo(f"  {sl['name']:<12} in {sl['inputs']:>3} B, out {sl['outputs']:>3} B: "
                   f"{sl['message_cycle_bits']:>5} t_bit = {ms(sl['message_cycle_s'])} "
                   f"(at max T_SDR {ms(sl['message_cycle_worst_s'])})")
    typer.echo(f"token {s['token_bits']} t_bit = {ms(s['token_s'])}; GAP update {s['gap_bits']} t_bit = "
               f"{ms(s['gap_s'])}; Global_Control {s['global_control_bits']} t_bit + T_ID2 = "
               f"{ms(s['global_control_with_idle_s'])}")
    est = s["bus_cycle_estimate_s"]
    typer.echo(f"bus cycle T_BC = {s['bus_cycle_bits']} t_bit = {ms(s['bus_cycle_s'])} (every slave at max T_SDR: "
               f"{ms(s['bus_cycle_worst_s'])}); published estimate {ms(est)} "
               f"({100 * (s['bus_cycle_s'] / est - 1):+.1f} %)")
    m = s["master"]
    typer.echo(f"master application cycle {ms(m['cycle_s'])} +- {ms(m['spread_s'])} (uniform)")
    atoms = s["freeze_to_unsync"]
    typer.echo(f"FREEZE -> UNSYNC: {ms(atoms[0]['D_s'])} + m x T_BC, m = {atoms[0]['m']}..{atoms[-1]['m']} "
               f"({ms(atoms[0]['D_s'])} .. {ms(atoms[-1]['D_s'])}); UNSYNC lands at phase "
               f"{', '.join(format(a['unsync_phase_in_T0'], '.2f') for a in atoms)} of its T0 interval"
               + (" (slave clocks restarted at FREEZE)" if s["slave_clock"] == "freeze"
                  else " after FREEZE; free-running slave clocks add a phase uniform on [0, T0)"))
    ev = {r["d"]: r["probability"] for r in s["event_simulation"]["delay_distribution"]}
    typer.echo(f"delay d from FREEZE to applying r [T0 = {s['T0_s'] * 1e3:g} ms] "
               f"(closed form; event simulation of {s['event_simulation']['periods']} periods):")
    for row in s["delay_distribution"]:
        typer.echo(f"  d = {row['d']}: {100 * row['probability']:6.2f} %   ({100 * ev.get(row['d'], 0.0):6.2f} %)")
    typer.echo(f"mean delay {ms(s['mean_delay_s'])}:")
    for t in s["terms"]:
        typer.echo(f"  {t['term']:<58} {ms(t['mean_s'])}  ({t['owner']})")
    sh = s["shares"]
    free = s["slave_clock"] == "free"
    if m["spread_s"] > 0:
        spread = "the master's cycle" + (" and the clock phase carry" if free else " carries all of") + " its spread"
    else:
        spread = "the clock phase carries all of its spread" if free else "the master's cycle is constant, so is the delay"

    typer.echo(f"dominant: {s['dominant']} ({', '.join(f'{k} {100 * v:.0f} %' for k, v in sh.items())} of the mean "
               f"delay); {spread}, and the bus alone (a master writing at once) would give d = "
               f"{' or '.join(map(str, s['bus_only_delays']))} every period")
    typer.echo(f"the FREEZE waits for the next bus cycle after the master's clock asks: up to "
               f"{ms(s['event_simulation']['freeze_lag_max_s'])} late in the event simulation (sampling jitter)")
    fits = "fits" if s["N_fits"] else "is too small"
    typer.echo(f"smallest N whose period exceeds the largest delay ({s['d_max']} T0) and holds a period's bus "
               f"traffic: N = {s['N_min']}; the spec's N = {s['N']} {fits}")
    g = s["design_grid"]
    source = "measured network.delays" if g["source"] == "measured" else "the bus model (no measured delays)"
    typer.echo(f"design grid: delays {g['delays']} with probabilities "
               f"[{', '.join(f'{p:.4g}' for p in g['probabilities'])}] from {source}")
    c = s["comparison"]
    if c is not None:
        rows = "; ".join(f"d = {r['d']}: {100 * r['measured']:.2f} % vs {100 * r['model']:.2f} %" for r in c["rows"])
        typer.echo(f"measured vs model: {rows}; total variation {100 * c['total_variation']:.2f} percentage points"
                   + ("" if c["same_set"] else "; the delay sets differ"))
