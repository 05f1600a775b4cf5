"""``maglevctl verify``: independent stability certificates; the exit code is a CI gate."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import FORCE_HELP, run


def default_certificate_path(design: Path) -> Path:
    """``<design stem>.certificate.json`` beside the design: two designs in one folder never share one."""
    return design.with_name(f"{design.stem}.certificate.json")


def verify(
    design: Path = typer.Argument(..., help="Design file (design.h5 with /local, /remote, /kalman)."),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Certificate to write [default: <design stem>.certificate.json beside the design]."
    ),
    plant: Path | None = typer.Option(
        None, "--plant", help="Plant spec to check against (its sha256 must match the design's)."
    ),
    require: str | None = typer.Option(
        None, "--require",
        help="Comma-separated gating checks [default: model_match,spectral_radius,lyapunov_exact,mean_square,"
             "robust_sampled,attenuation,amplitude,observer]. Names: spectral_radius, lyapunov_float, lyapunov_exact, "
             "mean_square, jsr, observer, out_of_grid, model_match, robust (proven bracket), robust_sampled, "
             "attenuation, amplitude.",
    ),
    junit: Path | None = typer.Option(
        None, "--junit",
        help="Also write the checks as JUnit XML (one testcase per check; a failed required check a failure, "
             "a failed informational one skipped) for a CI system's test report.",
    ),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print the certificate instead of a summary."),
) -> None:
    """Recompute the design from the spec, check it independently, write the certificate.

    Exit 0 when every required check passes, 1 when one fails (named), 2 for bad input.
    """

    def body() -> None:
        result = verify_command(design, output, plant, require, force=force, junit=junit)
        if json_out:
            from maglevctl.io.certificate import dumps_certificate

            typer.echo(dumps_certificate(result["certificate"]), nl=False)
        else:
            print_verify(result)
        raise_if_failed(result)

    run(body)


def parse_required(require: str | None) -> tuple[str, ...]:
    """The gating checks of ``--require`` (default: the certify stage's DEFAULT_REQUIRED)."""
    from maglevctl.certify.stage import DEFAULT_REQUIRED
    from maglevctl.domain.errors import InputFileError
    from maglevctl.io.certificate import CHECK_NAMES

    if require is None:
        return tuple(DEFAULT_REQUIRED)
    required = tuple(x.strip() for x in require.split(",") if x.strip())
    unknown = [x for x in required if x not in CHECK_NAMES]
    if unknown or not required:
        raise InputFileError(f"--require: unknown check(s) {unknown or [require]}; names: {', '.join(CHECK_NAMES)}")
    return required


def verify_command(design: Path, output: Path | None, plant: Path | None, require: str | None = None,
                   force: bool = False, loaded: Any = None, junit: Path | None = None) -> dict[str, Any]:
    """Everything ``verify`` does but printing: check, write the certificate, return the summary.

    The summary has ``certificate`` (the document written), ``output``,
    ``passed``, ``failed`` and ``required``.  ``loaded`` (a LoadedSpec) may
    stand in for ``plant`` when the caller already loaded it.  ``junit``: also
    write the checks as JUnit XML there (:mod:`maglevctl.io.junit`).
    """
    from maglevctl.certify.stage import verify_design
    from maglevctl.domain.spec import load_spec_file
    from maglevctl.io.certificate import with_array_hashes, write_certificate
    from maglevctl.io.design_h5 import design_array_digests, read_design
    from maglevctl.io.output import guard_not_inputs, guard_output

    from maglevctl.io.inputs import require_input_file

    required = parse_required(require)
    require_input_file(design, "design file")  # before naming its certificate after it
    out = output if output is not None else default_certificate_path(design)
    guard_not_inputs([out, junit], [("design file", design), ("plant spec", plant)])
    guard_output(out, force=force, what="certificate")
    if junit is not None:
        if Path(junit).absolute() == Path(out).absolute():
            from maglevctl.domain.errors import OutputError

            raise OutputError(f"--junit {junit}: is the certificate's path; give the JUnit report its own file")
        guard_output(junit, force=force, what="JUnit report")
    d = read_design(design)
    if loaded is None and plant is not None:
        loaded = load_spec_file(plant)
    total, each = design_array_digests(design)
    result = verify_design(d, total, loaded, required)
    cert = with_array_hashes(result.certificate, each)
    if junit is None:
        write_certificate(out, cert)
    else:
        from maglevctl.io.junit import write_junit_with

        write_junit_with(junit, cert, lambda: write_certificate(out, cert),
                         describe=lambda c: _headline(c).splitlines()[0])
    return {"certificate": cert, "output": str(out), "design": str(design),
            "junit": None if junit is None else str(junit),
            "passed": result.passed, "failed": list(result.failed),
            # the design's own gate (a policy, objective or certificate may change the default one)
            "required": [c["name"] for c in cert["checks"] if c["required"]]}


def raise_if_failed(result: dict[str, Any]) -> None:
    """Exit 1 (VerificationFailed) naming the failed required checks."""
    from maglevctl.domain.errors import VerificationFailed

    if not result["passed"]:
        raise VerificationFailed(f"verification failed: {', '.join(result['failed'])} ({result['design']})")


def print_verify(result: dict[str, Any]) -> None:
    """The human-readable verify summary (the same for ``verify`` and ``pipeline``)."""
    from maglevctl.domain.text import shown_all

    result = shown_all(result)  # names and paths from the input, non-printables escaped
    for c in result["certificate"]["checks"]:
        flag = "PASS" if c["passed"] else "FAIL"
        gate = "required" if c["required"] else "info"
        typer.echo(f"  {flag}  {c['name']:<16} ({gate})  {_headline(c)}")
    typer.echo(f"wrote {result['output']}")
    if result.get("junit"):
        typer.echo(f"wrote {result['junit']}")
    if result["passed"]:
        typer.echo(f"verified: every required check passed ({', '.join(result['required'])})")


#: Failing robustness samples printed in the summary (all are in the certificate).
SHOWN_ROBUST_FAILURES = 3


def _factors(f: dict) -> str:
    return ", ".join(f"{p}=[{', '.join(f'{x:.4f}' for x in v)}]" for p, v in f["factors"].items()) + \
        f", mass={f['mass']:.4f}"


def _robust_headline(n: dict) -> str:
    from maglevctl.cli.format import fmt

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


def _bracket_headline(n: dict) -> str:
    from maglevctl.cli.format import fmt

    if n.get("vacuous"):
        return f"VACUOUS: {n['vacuous']}"
    ku = n["k_unstable"]
    head = (f"PROVEN, output feedback, over the box: k in [{fmt(n['k_proven'], 3, 'g')}, "
            f"{'none found' if ku is None else fmt(ku, 3, 'g')}] standard deviations "
            f"({n['sub_boxes']} sub-boxes, {len(n['moving_parameters'])} parameters moving"
            + (f", fixed at nominal: {', '.join(n['fixed_at_nominal'])}" if n["fixed_at_nominal"] else "") + ")")
    if ku is None:
        return head
    vec = ", ".join(f"{k}={v:.4f}" for k, v in n["unstable_factors"].items())
    return (head + f"\n      unstable at k={fmt(ku, 3, 'g')} under the periodic delay sequence "
            f"{n['unstable_delay_sequence']} (growth {fmt(n['unstable_growth_per_period'], 5)} per period): {vec}")


def _headline(c: dict) -> str:
    from maglevctl.cli.format import fmt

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
            if n.get("worst_offset_m") is None:
                return "; ".join(n["problems"]) or n.get("reason", "")
            return (f"static offset of the deployed loop {fmt(n['nominal_offset_m'] * 1e3, 4, 'g')} mm nominal, "
                    f"worst {fmt(n['worst_offset_m'] * 1e3, 4, 'g')} mm over {n['plants']} sampled plants "
                    f"({n['plants_above_gamma']} above gamma {fmt(n['gamma'] * 1e3, 4, 'g')} mm)")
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
            if "reason" in n:
                return n["reason"]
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
