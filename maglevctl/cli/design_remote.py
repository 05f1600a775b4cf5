"""``maglevctl design-remote``: the remote coordinating level (docs/method.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import FORCE_HELP, echo_json, note, run
from maglevctl.cli.compare import print_comparison
from maglevctl.domain.format import fmt, fmt_mm
from maglevctl.domain.text import shown_all


def design_remote(
    plant: Path = typer.Argument(..., help="Plant spec (YAML)."),
    design: Path | None = typer.Argument(
        None, help="Design file with /local (from design-local). Omitted: the local level is designed first."
    ),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Design file to write [default: DESIGN in place, or design.h5]."
    ),
    integral: bool | None = typer.Option(
        None, "--integral/--no-integral", help="Remote integral action [default: the spec's remote_design.integral]."
    ),
    solver: str | None = typer.Option(None, "--solver", help="SDP solver: auto (IPM), IPM, CVXOPT, CLARABEL or SCS."),
    per_delay: bool = typer.Option(True, "--per-delay/--no-per-delay", help="Also report each delay's best rate alone."),
    tradeoff: int = typer.Option(
        0, "--tradeoff", min=0, max=50,
        help="Also tabulate, at this many rates from the written one up to theta_max, the Pareto table of the "
             "deployable design (theta, gamma, ||F||, offset, amplitude headroom, robust share); with "
             "remote_design.deployable false, gain norm and offset of the decay-rate gains.",
    ),
    policy: str | None = typer.Option(
        None, "--policy", help="Delay policy: gridded (apply on arrival, any delay) or buffered (apply at the "
                               "largest delay; a later packet is a dropout) [default: the spec's network.policy].",
    ),
    objective: str | None = typer.Option(
        None, "--objective", help="worst-case (any delay sequence) or mean-square (i.i.d. delays with the spec's "
                                  "probabilities) [default: the spec's remote_design.objective].",
    ),
    certificate: str | None = typer.Option(
        None, "--certificate", help="Lyapunov certificate of a gridded worst-case design: common or "
                                    "delay-dependent [default: the spec's remote_design.certificate].",
    ),
    compare: bool = typer.Option(
        False, "--compare", help="Design every policy/objective and print one row each (certified rates, ||F||, "
                                 "offset, robust share, simulated settling time); writes nothing.",
    ),
    gate_check: bool = typer.Option(
        True, "--gate-check/--no-gate-check",
        help="Before writing, run verify's default gate on the design (the same checks, scenarios, seeds and "
             "tolerances); if it fails, name the failing checks, exit 1 and write nothing.",
    ),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary instead of text."),
) -> None:
    """Design the common remote gain over the delay set, and the delay-dependent Kalman gains.

    Gridded LMIs (one gain for every delay) with a search for the largest
    certified decay rate theta (searched between remote_design.theta_search_min
    and theta_search_max); every accepted theta is re-checked with numpy, and
    the written gain is re-solved at a backed-off fraction of the largest
    certified rate (or at remote_design.theta_design).
    Writes /remote and /kalman (and /local when no design file is given).
    """

    def body() -> None:
        from maglevctl.api import commands  # lazy: the whole library (numpy, scipy, control, h5py): 2.6 s

        if compare:
            doc = commands.compare(plant, design, integral=integral, solver=solver, policy=policy,
                                   objective=objective, certificate=certificate)
            if json_out:
                echo_json(doc)
            else:
                print_comparison(doc["plant"], doc["rows"])
            return
        summary = commands.design_remote(plant, design, output, integral=integral, solver=solver,
                                         per_delay=per_delay, tradeoff=tradeoff, force=force, policy=policy,
                                         objective=objective, certificate=certificate, gate_check=gate_check,
                                         note=note, on_step=None if json_out else _progress,
                                         on_estimate=None if json_out else _estimate)
        if json_out:
            echo_json(summary)
        else:
            print_remote_summary(summary)

    run(body)


def _estimate(estimate: Any) -> None:
    typer.echo(f"design-remote: {estimate.describe()}", err=True)


def _progress(step: Any) -> None:
    mark = "verified" if step.verified else "rejected"
    cert = f", certifies {step.theta_certified:.3f} 1/s" if step.theta_certified > float("-inf") else ""
    typer.echo(f"  solve: theta {step.theta:8.3f} 1/s  {mark:<9} (solver: {step.status}{cert})", err=True)


def _times(ratio: float) -> str:
    return "" if ratio == 1 else f"{ratio:g} x "


def print_remote_summary(s: dict[str, Any]) -> None:
    """The human-readable design-remote summary (the same for ``design-remote`` and ``pipeline``)."""
    s = shown_all(s)  # names and paths from the input, non-printables escaped
    typer.echo(f"remote design for {s['plant']}: N = {s['N']}, T = {s['T'] * 1e3:g} ms, delays {s['delays']}, "
               f"{'with' if s['integral'] else 'without'} integral action, F is {s['F_shape'][0]} x {s['F_shape'][1]}")
    policy, objective = s.get("policy", "gridded"), s.get("objective", "worst-case")
    if policy != "gridded" or objective != "worst-case" or s.get("certificate", "common") != "common":
        late = f", late packets (dropouts) at p = {s['late_probability']:g}" if policy == "buffered" else ""
        wc = "" if s.get("theta_max_worst_case") is None else \
            f"; the common worst-case design reaches {s['theta_max_worst_case']:.3f} 1/s"
        typer.echo(f"  policy {s['policy']}{late}; objective {s['objective']}; certificate {s['certificate']}{wc}")
    bound = s.get("theta_search_bounds")
    beyond = (f", above the search bound {fmt(bound[1], 3, 'g')} 1/s: a solve inside it certified more"
              if bound is not None and s["theta_max"] > bound[1] else "")
    typer.echo(f"  largest certified common decay rate {fmt(s['theta_max'], 3)} 1/s{beyond}; gain written at theta "
               f"{fmt(s['theta_used'], 3)} 1/s ({s['backoff'] * 100:.0f} % of it), which certifies "
               f"{fmt(s['theta_certified'], 3)} 1/s")
    radii = ", ".join(f"d={d}: {v:.4f}" for d, v in s["spectral_radius"].items())
    typer.echo(f"  closed-loop spectral radius per delay: {radii} (bound exp(-theta T) = {s['bound_exp_minus_theta_T']:.4f})")
    typer.echo(f"  what limits theta: open loop (F = 0) {fmt(s['theta_open_loop'], 3)} 1/s", nl=False)
    if s["theta_per_delay_alone"]:
        cap = s["theta_per_delay_cap"]

        def _alone(v: float | None) -> str:
            if v is None:
                return "no stabilising gain even at theta = 0"
            return f">= {fmt(v, 2)} 1/s (the search stops there)" if cap is not None and v >= cap * (1 - 1e-9) \
                else f"{fmt(v, 2)} 1/s"

        alone = ", ".join(f"d={d}: {_alone(v)}" for d, v in s["theta_per_delay_alone"].items())
        typer.echo(f"; each delay alone {alone}; common {fmt(s['theta_max'], 2)} 1/s")
        worst = []
        for d, radii_d in s["per_delay_gain_radii"].items():
            bad = [k for k, x in radii_d.items() if x >= 1.0]
            if bad:
                worst.append(f"the d={d} gain is unstable at d={','.join(bad)}")
        # Per-delay rates come from a search at 1 1/s tolerance (workflow.PER_DELAY_TOLERANCE).
        gain = max((v for v in s["theta_per_delay_alone"].values() if v is not None), default=float("-inf")) \
            - s["theta_max"]
        if gain <= 1.0:
            typer.echo("  no delay alone allows more than the common rate: the plant (modes the references cannot "
                       "move), not the delay uncertainty, limits theta")
        elif worst:
            typer.echo("  single-delay gains do not survive the other delays (" + "; ".join(worst)
                       + "): the delay uncertainty, not the plant, is the bottleneck")
    else:
        typer.echo("")
    dep = s.get("deployable")
    if dep is not None:
        typer.echo(f"  deployable gain: theta {dep['theta']:.2f} 1/s, attenuation gamma {dep['gamma_m'] * 1e3:.3g} mm "
                   f"(required <= {dep['gamma_required_m'] * 1e3:.3g} mm on the nominal plant: "
                   f"{_times(dep['gamma_ratio'])}the local level's own offset, each scenario plant against its own), "
                   f"|r| <= {max(dep['r_max_V']):g} V and |v| <= {min(dep['v_max_V']):g} V on the load's invariant "
                   f"ellipsoid (alpha {dep['alpha']:g}, headroom {dep['amplitude_margin'] * 100:.1f} %)")
        fail = dep["failing_scenarios"]
        typer.echo(f"  robust: designed on {len(dep['design_scenarios'])} scenario plants "
                   f"({', '.join(dep['design_scenarios'])}) in {dep['rounds']} rounds; checked on "
                   f"{dep['checked_scenarios']} others: "
                   + ("all stable under delay switching and within their attenuation bounds"
                      if not fail else f"{len(fail)} still fail ({', '.join(fail[:5])}): the search stopped at "
                      "remote_design.robust_rounds; more rounds may converge (at most 10)")
                   + f"; the design's X certifies every block on {dep.get('common_x_scenarios', 0)} of them")
    typer.echo(f"  gain ||F||_2 = {s['gain_norm']:.4g}")
    if s.get("observer_error_decay"):
        dec = ", ".join(f"d={d}: {v:.3f}" for d, v in s["observer_error_decay"].items())
        typer.echo(f"  observer error decay per period (spectral radius of (I - L C) A*(d)): {dec}")
    off = s["static_load_offset_m"]
    if off is not None:
        hier = ", ".join(f"d={d}: {fmt_mm(z)}" for d, z in off["hierarchical"].items())
        local = "unstable (no steady state)" if off["local_only"] is None else fmt_mm(off["local_only"])
        typer.echo(f"  static offset under the load (linear model): {hier}; local-only {local}"
                   + (" (the integrator removes it)" if s["integral"] else ""))
    if s["symmetry"] is not None:
        sym = s["symmetry"]
        typer.echo(f"  cyclic symmetry {sym['group']}: the LMI split into {len(sym['block_states'])} frequency blocks of "
                   f"{', '.join(map(str, sym['block_states']))} states (gain and certificate re-checked on the full model)")
    typer.echo(f"  solver {s['solver']}, {s['n_solves']} solves, {s['solve_time_s']:.2f} s")
    if s.get("tradeoff") and s.get("deployable") is not None:
        typer.echo("  Pareto table (deployable LMIs on the design set, attenuation relaxed to see its cost; "
                   "robust share with the requirements as set):")
        typer.echo(f"    {'theta [1/s]':>11}  {'gamma [mm]':>10}  {'||F||_2':>9}  {'offset [mm]':>11}  "
                   f"{'headroom':>8}  {'robust':>6}")

        def _f(v, fmt):
            return "-" if v is None else format(v, fmt)

        for row in s["tradeoff"]:
            typer.echo(f"    {row['theta']:>11.2f}  {_f(row['gamma_m'] and row['gamma_m'] * 1e3, '10.4g')}  "
                       f"{_f(row['gain_norm'], '9.4g')}  "
                       f"{_f(row['static_load_offset_m'] and row['static_load_offset_m'] * 1e3, '11.3g')}  "
                       f"{_f(row['amplitude_margin'], '8.1%')}  {_f(row['robust_share'], '6.0%')}"
                       + ("" if row.get("solved", True) else "  (above a failed rate: not solved)"))
    elif s.get("tradeoff"):
        typer.echo("  rate against gain (certified gains, one solve each; choose remote_design.theta_design):")
        typer.echo(f"    {'theta [1/s]':>11}  {'||F||_2':>9}  {'max rho':>7}  {'static offset':>13}")
        for row in s["tradeoff"]:
            off = "-" if row["static_load_offset_m"] is None else fmt_mm(row["static_load_offset_m"])
            typer.echo(f"    {row['theta']:>11.2f}  {row['gain_norm']:>9.4g}  {row['max_spectral_radius']:>7.4f}  "
                       f"{off:>13}")
    if "gate_check" in s:
        typer.echo(f"  verify's default gate, checked before writing: {s['gate_check']}")
    typer.echo(f"wrote {s['output']}")
