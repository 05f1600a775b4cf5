"""One line per check of a certificate: what ``verify`` prints, the JUnit report's message, and the reason a
gate refusal names.

Each headline is read from the check's ``numbers`` in the certificate document (never recomputed): a
check whose numbers changed shape (a newer schema) still prints its method.
"""

from __future__ import annotations

from typing import Any

from maglevctl.domain.format import fmt

#: Failing robustness samples printed in the summary (all are in the certificate).
SHOWN_ROBUST_FAILURES = 3


def _factors(f: dict[str, Any]) -> str:
    out = ", ".join(f"{p}=[{', '.join(f'{x:.4f}' for x in v)}]" for p, v in f["factors"].items()) + \
        f", mass={f['mass']:.4f}"
    if "position_offsets_m" in f:
        out += ", position offsets [m]=[" + ", ".join(f"({x:.2e}, {y:.2e})" for x, y in f["position_offsets_m"]) + "]"
    if "T0_factor" in f:
        out += f", T0={f['T0_factor']:.4f}"
    return out


def _robust_headline(n: dict[str, Any]) -> str:
    pair = ("" if n["worst_pair_radius"] is None else
            f", worst pair rho {fmt(n['worst_pair_radius'], 4)} at d={n['worst_pair']} ({n['worst_pair_scenario']})")
    head = (("VACUOUS: " + n["vacuous"] + "; " if n.get("vacuous") else "") + "SAMPLED, state feedback: "
            f"{n['scenarios_checked']} scenarios ({n['samples']} samples, seed {n['seed']}, "
            f"{n['one_at_a_time_points']} one-at-a-time points): "
            f"worst rho {fmt(n['worst_radius'], 4)} ({n['worst_radius_scenario']}){pair}; {len(n['failures'])} failing")
    lines = [head] + [
        f"      fails: {f['scenario']}: rho {fmt(f['worst_radius'], 4)} at d={f['worst_radius_delay']}"
        + ("" if f["worst_pair_radius"] is None else f", pair rho {fmt(f['worst_pair_radius'], 4)}")
        + f", P decreases {f['P_decreases']}; {_factors(f)}"
        for f in n["failures"][:SHOWN_ROBUST_FAILURES]]
    return "\n".join(lines)


def _bracket_headline(n: dict[str, Any]) -> str:
    if n.get("vacuous"):
        return f"VACUOUS: {n['vacuous']}"
    ku = n["k_unstable"]
    head = (f"PROVEN, output feedback, over the box: k in [{fmt(n['k_proven'], 3, 'g')}, "
            f"{'none found' if ku is None else fmt(ku, 3, 'g')}] standard deviations "
            f"({n.get('certificate_kind', 'common')} Lyapunov function, {n['sub_boxes']} sub-boxes, "
            f"{len(n['moving_parameters'])} parameters moving"
            + (f", fixed at nominal: {', '.join(n['fixed_at_nominal'])}" if n["fixed_at_nominal"] else "") + ")")
    if ku is None:
        return head
    vec = ", ".join(f"{k}={v:.4f}" for k, v in n["unstable_factors"].items())
    return (head + f"\n      unstable at k={fmt(ku, 3, 'g')} under the periodic delay sequence "
            f"{n['unstable_delay_sequence']} (growth {fmt(n['unstable_growth_per_period'], 5)} per period): {vec}")


def check_headline(c: dict[str, Any]) -> str:
    """The one-line (robust checks: a few lines) summary of certificate check ``c``: its numbers, or its method."""
    n = c["numbers"]
    name = c["name"]
    try:
        if "reason" in n:
            return n["reason"]
        if name == "robust_sampled":
            return _robust_headline(n)
        if name == "robust":
            return _bracket_headline(n)
        if name == "observer":
            return ("joint loop rho per delay " + ", ".join(f"d={k}: {fmt(v, 4)}" for k, v in n["radii"].items())
                    + f"; switching certified ({n['proof']}): {n['switching_certified']}")
        if name == "attenuation":
            return "; ".join(n["problems"]) or (
                f"gamma {fmt(n['gamma'], 4, 'g')} m (static offset bound); sweep peak per delay "
                + ", ".join(f"d={k}: {fmt(v, 4, 'g')}" for k, v in n["sweep_peak"].items()) + "; bounded-real exact")
        if name == "offset_sampled":
            return "; ".join(n["problems"]) or (
                f"static offset of the deployed loop {fmt(n['nominal_offset_m'] * 1e3, 4, 'g')} mm nominal, "
                f"worst {fmt(n['worst_offset_m'] * 1e3, 4, 'g')} mm over {n['plants']} sampled plants "
                f"({n['plants_above_gamma']} above gamma {fmt(n['gamma'] * 1e3, 4, 'g')} mm)")
        if name == "attenuation_output":
            proven = [v for v in n["nominal_proven_bound_m"].values() if v is not None]
            nominal = (f"proven {fmt(max(proven) * 1e3, 4, 'g')} mm at nominal per held delay"
                       if proven and len(proven) == len(n["nominal_proven_bound_m"]) else "not proven at nominal")
            worst = n["worst_sampled_peak_m"]
            return "; ".join(n["problems"][:2]) or (
                f"H-infinity load-to-gap gain of the deployed loop {nominal}, worst sampled "
                + (f"{fmt(worst * 1e3, 4, 'g')} mm" if worst is not None else "-")
                + f" over {n['plants']} plants (gamma {fmt(n['gamma'] * 1e3, 4, 'g')} mm)")
        if name == "amplitude_output":
            proven = [max(v) for v in n["v_bound_proven"].values() if v is not None]
            proven_r = [max(v) for v in n["r_bound_proven"].values() if v is not None]
            nominal = (f"proven |r| <= {fmt(max(proven_r), 3, 'g')} V, |v| <= {fmt(max(proven), 3, 'g')} V at "
                       "nominal per held delay" if proven and len(proven) == len(n["v_bound_proven"])
                       else "not proven at nominal")
            return "; ".join(n["problems"][:2]) or (
                f"deployed loop {nominal}; worst sampled {fmt(n['worst_sampled_ratio'], 3, 'g')} x the limits over "
                f"{n['plants']} plants (r_max {fmt(max(n['r_max']), 3, 'g')} V, v_max {fmt(min(n['v_max']), 3, 'g')} V)")
        if name == "amplitude":
            return "; ".join(n["problems"][:3]) or (
                "r_max " + ", ".join(fmt(x, 3, "g") for x in n["r_max"]) + " V, v_max "
                + ", ".join(fmt(x, 3, "g") for x in n["v_max"]) + " V (proven bound "
                + ", ".join(fmt(x, 3, "g") for x in n["v_bound"]) + " V with the load's direct effect); "
                "ellipsoid exact")
        if name == "spectral_radius":
            return ("rho per delay " + ", ".join(f"d={k}: {fmt(v, 4)}" for k, v in n["radii"].items())
                    + f" (bound {fmt(n['bound'], 4)})")
        if name == "mean_square":
            return f"rho(sum p_d A(d) (x) A(d)) = {fmt(n['spectral_radius'], 4)}"
        if name == "jsr":
            return f"joint spectral radius in [{fmt(n['lower'], 4)}, {fmt(n['upper'], 4)}]"
        if name == "model_match":
            return "; ".join(n["problems"]) or "stored matrices equal the recomputed ones"
        if name == "out_of_grid":
            return "rho per delay " + ", ".join(f"d={k}: {fmt(v, 4)}" for k, v in n["radii"].items())
        if name == "lyapunov_exact":
            return f"exact: P > 0 {n['p_positive_definite']}, decrease {n['decrease_positive_definite']}"
        if name == "lyapunov_float":
            return "min relative eigenvalue of lam P - A'PA: " + ", ".join(
                f"d={k}: {fmt(v, 3, 'g')}" for k, v in n["decrease_min_eig_rel"].items())
        if name == "late_packet":
            return (f"dropouts at p = {n['late_probability_checked']:g}: second-moment radius "
                    f"{n['second_moment_radius']:.4f}, exact {bool(n['exact'] and n['exact']['passed'])}; "
                    f"tolerates p <= {n['late_probability_tolerated']:.3f}")
        if name == "mean_square_exact":
            return (f"exact mean-square decrease {n['exact']['passed']} at theta {n['theta_claimed']:.3f} 1/s; "
                    f"mean-square rate {n['mean_square_rate']:.3f} 1/s")
        if name == "fallback":
            return "; ".join(n["problems"]) or (
                f"rho_H {fmt(n['rho_hierarchical'], 4)}, local-only {fmt(n['rho_local_only'], 4)}; loss gain "
                f"{fmt(n['gamma_loss'], 4, 'g')}, reconnection transient bound {fmt(n['gamma_blend'], 4, 'g')}; "
                f"stable with >= {n['dwell_periods']} periods ({fmt(n['dwell_s'], 3, 'g')} s) up between losses")
        if name == "lyapunov_delay_dependent":
            return f"exact: P_d > 0 {n.get('p_positive_definite')}, every pair {n.get('pair_decrease_positive_definite')}"
    except (KeyError, TypeError, AttributeError):
        pass  # a check whose numbers changed shape (a newer schema) still prints its method
    return c["method"]
