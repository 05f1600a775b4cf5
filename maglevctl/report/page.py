"""The design review of a build directory: sections built from the artefacts, rendered by Jinja2.

Each section reads what the directory holds and renders whatever is there:
checks, /remote fields and traces added later appear without changes here.
Numbers come from the artefacts through :mod:`maglevctl.report.fmt`; the
figures are drawn from the stored matrices and traces
(:mod:`maglevctl.report.figures`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from markupsafe import Markup, escape
import jinja2

from maglevctl._version import __version__
from maglevctl.report import figures
from maglevctl.report.artefacts import ArtefactDir, H5View, Val
from maglevctl.report.blocks import block, fig, kv, para, sub, table
from maglevctl.report.fmt import NOT_APPLICABLE, flag, num, poles, text, value
from maglevctl.report.reproduction import reproduction_section
from maglevctl.domain.parallel import default_workers, fork_map
from maglevctl.io.specs import validate_spec
from maglevctl.export.render import template_dir
from maglevctl.local.design import actuator_discrete_model

#: Units of the plant spec's fields (labels only; the numbers come from design.h5).
UNITS: dict[str, str] = {
    "R": "Ω", "L": "H", "K1": "N/A", "K2": "N/m", "K3": "V/m", "Q": "V·s/m", "voltage_limit": "V",
    "position": "m", "mass": "kg", "Jxx": "kg·m²", "Jyy": "kg·m²", "Jzz": "kg·m²", "T0": "s", "time": "s",
    "V": "V²", "W": "V²", "theta": "1/s", "theta_max": "1/s", "theta_certified": "1/s", "theta_open_loop": "1/s",
    "theta_min": "1/s", "theta_design": "1/s", "tolerance": "1/s", "model_mass": "kg",
}

#: Design files a build directory may hold, with the title of their remote level.
DESIGNS: tuple[tuple[str, str, str, str], ...] = (
    ("design.h5", "design.certificate.json", "design_remote.json", "without remote integral action"),
    ("design_integral.h5", "design_integral.certificate.json", "design_remote_integral.json", "with remote integral action"),
)

#: Steps of the Kalman predictor's error-decay plot (remote periods).
KALMAN_DECAY_STEPS = 40


def _src_note(src: str) -> Markup:
    return Markup(f'<span class="src">{escape(src)}</span>')


# --------------------------------------------------------------------------- plant


def _first_design(art: ArtefactDir) -> H5View | None:
    for name, *_ in DESIGNS:
        h = art.h5(name)
        if h is not None:
            return h
    return None


def plant_section(art: ArtefactDir) -> dict[str, Any] | None:
    h = _first_design(art)
    check = art.json("check.json")
    if h is None and check is None:
        return None
    blocks: list[dict[str, Any]] = []
    if h is not None:
        spec = h.data_json("plant/spec_resolved_json")
        plat = spec["platform"]
        rows = [("name", text(spec["name"]), ""), ("description", text(spec.get("description")), ""),
                ("platform kind", text(plat["kind"]), "")]
        for key in ("mass",):
            if plat.get(key) is not None:
                rows.append((key, num(plat[key]), UNITS.get(key, "")))
        if plat.get("inertia") is not None:
            for k, c in plat["inertia"].items():
                rows.append((k, num(c), UNITS.get(k, "")))
        samp = spec["sampling"]
        rows += [("T0 (local period)", num(samp["T0"]), "s"), ("N (remote period T = N T0)", num(samp["N"]), "")]
        net = spec.get("network")
        if net is not None:
            rows.append(("network delays", value(net["delays"]), "T0"))
            probs = net.get("probabilities")
            if probs is not None and probs.value is None:  # the spec's default (docs: "uniform if omitted")
                rows.append(("delay probabilities",
                             Markup(f'<span class="str" data-src="{escape(probs.src)}" data-null="1">uniform</span>'),
                             ""))
            elif probs is not None:
                rows.append(("delay probabilities", value(probs), ""))
        kal = spec.get("kalman")
        if kal is not None:
            rows += [("Kalman V (process noise, V·I)", num(kal["V"]), ""), ("Kalman W (measurement noise, W·I)",
                                                                             num(kal["W"]), "V²")]
        load = spec.get("disturbances")
        if load is not None and load.get("load") is not None:
            ld = load["load"]
            rows += [("load mass", num(ld["mass"]), "kg"), ("load position", value(ld["position"]), "m"),
                     ("load time", num(ld["time"]), "s")]
        blocks.append(kv("Platform, sampling, network", rows))
        acts = spec["actuators"]
        keys = [k for k in acts.value[0] if k != "name"]
        head = ["actuator"] + [f"{k} [{UNITS[k]}]" if k in UNITS else k for k in keys]
        body = [[text(a["name"])] + [value(a[k]) if k in a.value else Markup("&mdash;") for k in keys]
                for a in acts.elements()]
        blocks.append(table("Actuators (plant spec embedded in design.h5)", head, body))
        unc = spec.get("uncertainty")
        if unc is not None and unc.value:
            blocks.append(table("Parameter spreads (relative, for robustness and Monte Carlo; position absolute "
                                "[m], not drawn by the Monte Carlo, nor T0)",
                                [f"{k} [m]" if k == "position" else k for k in unc.value],
                                [[value(c) for _, c in unc.items()]]))
    if check is not None:
        rows = []
        for key, label in (("model", "platform model"), ("n_states", "states"), ("n_actuators", "actuators")):
            if check.get(key) is not None:
                rows.append((label, value(check[key]), ""))
        for key in ("platform_poles", "unstable_poles", "platform_discrete_poles"):
            if check.get(key) is not None:
                unit = "at T0 (z)" if "discrete" in key else "1/s"
                rows.append((key.replace("_", " "), poles(check[key]), unit))
        for key in ("controllable", "observable", "stabilisable", "detectable"):
            if check.get(key) is not None:
                rows.append((key, flag(check[key]), ""))
        for key in ("uncontrollable_modes", "unobservable_modes"):
            if check.get(key) is not None:
                rows.append((key.replace("_", " "), poles(check[key]), "1/s"))
        # Whatever else check.json holds (fields added later), shown as stored.
        shown = {"model", "n_states", "n_actuators", "platform_poles", "unstable_poles", "platform_discrete_poles",
                 "controllable", "observable", "stabilisable", "detectable", "uncontrollable_modes",
                 "unobservable_modes", "single_maglev_poles", "name", "plant_sha256"}
        for key, c in check.items():
            if key not in shown:
                rows.append((key, value(c), UNITS.get(key, "")))
        blocks.append(kv("Open loop (check.json)", rows))
        single = check.get("single_maglev_poles")
        if single is not None:
            blocks.append(table("Single-maglev open-loop poles [1/s]", ["actuator", "poles"],
                                [[Markup(escape(k)), poles(v)] for k, v in single.items()]))
    return {"id": "plant", "title": "Plant", "blocks": blocks}


# --------------------------------------------------------------------------- local


def _weights_text(w: Val) -> Markup:
    parts = []
    for k, c in w.items():
        if isinstance(c.value, dict):
            parts.append(Markup(f"{escape(k)}(z) = ({value(c['num'])}) / ({value(c['den'])})"))
        else:
            parts.append(Markup(f"{escape(k)} = {num(c)}"))
    return Markup("; ").join(parts)


def _plant_model(h: H5View, index: int):
    """The actuator's discrete model as the local design saw it, from the spec embedded in design.h5."""
    spec = validate_spec(json.loads(h.data("plant/spec_resolved_json").value))
    return actuator_discrete_model(spec, index)


def local_section(art: ArtefactDir) -> dict[str, Any] | None:
    h = _first_design(art)
    if h is None or not h.has("local"):
        return None
    summary = art.json("design_local.json")
    srows = {r["actuator"].value: r for r in summary["actuators"].elements()} if summary is not None else {}
    names = json.loads(h.attr("local", "actuators").value)
    blocks: list[dict[str, Any]] = []
    overview = []
    for i, name in enumerate(names):
        g = f"local/{name}"
        s = srows.get(name)
        overview.append([
            Markup(escape(name)),
            Markup("&mdash;") if s is None else num(s["order"]),
            num(h.attr(g, "gamma_opt")), num(h.attr(g, "gamma")), num(h.attr(g, "gamma_achieved")),
            num(h.attr(g, "backoff"), scale=100.0), text(h.attr(g, "method")),
            num(s.get("gain_margin")) if s is not None else Markup("&mdash;"),
            num(s.get("phase_margin_deg")) if s is not None else Markup("&mdash;"),
            num(s.get("closed_loop_spectral_radius")) if s is not None else Markup("&mdash;"),
        ])
    blocks.append(table("Controllers (design.h5 /local, design_local.json)",
                        ["actuator", "order", "γ_opt", "γ", "γ measured", "backoff [%]", "method", "gain margin",
                         "phase margin [deg]", "closed-loop ρ"], overview))
    for i, name in enumerate(names):
        g = f"local/{name}"
        s = srows.get(name)
        parts: list[dict[str, Any]] = []
        rows = [("weights", _weights_text(h.attr_json(g, "weights")), "")]
        if s is not None:
            rows += [("gain k", num(s["gain"]), ""), ("zeros", poles(s["zeros"]), "z"),
                     ("poles", poles(s["poles"]), "z")]
        parts.append(kv("Weights and zero-pole-gain form (controller e → v, e = r − y)", rows))
        sos = None
        for tag in ("plain", "integral"):
            sos = art.tsv(f"codegen/{tag}/labview/local_{name}_sos.tsv")
            if sos is not None:
                break
        if sos is not None:
            head = ["section", "b0", "b1", "b2", "a1", "a2"]
            body = [[Markup(str(r + 1))] + [num(sos[r, c], 6) for c in range(sos.value.shape[1])]
                    for r in range(sos.value.shape[0])]
            parts.append(table("Second-order sections (generated tables)", head, body,
                               note=Markup(f"each section (b0 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²); from "
                                           f"{_src_note(sos.src)}")))
        K = tuple(np.asarray(h.data(f"{g}/{m}").value, dtype=float) for m in "ABCD") + (h.attr(g, "T0").value,)
        try:
            G = _plant_model(h, i)
            G_t = (G.A, G.B, G.C, G.D, G.dt)
            gm = s.get("gain_margin") if s is not None else None
            pm = s.get("phase_margin_deg") if s is not None else None
            margins = tuple(x.value if x is not None and isinstance(x.value, (int, float)) else None for x in (gm, pm))
            svg = figures.local_loop_figure(name, K, G_t, h.attr_json(g, "weights").value, h.attr(g, "gamma").value,
                                            f"local-{name}", margins=margins)
            parts.append(fig(svg, Markup(
                f"{escape(name)}: loop gain with gain and phase crossovers marked (dashed; the margins are "
                "design-local's, as in the table above), and the closed-loop "
                "sensitivities against the mixed-sensitivity bounds γ/|W| (dashed). Drawn from the stored "
                "controller and the actuator's ZOH model from the embedded spec.")))
        except Exception as exc:  # a spec this version cannot rebuild: say so, keep the numbers
            parts.append(para(f'<p class="note">loop plots unavailable: {escape(str(exc))}</p>'))
        blocks.append(sub(f"Actuator {name}", parts, sid=f"local-{name}"))
    if summary is not None and summary.get("local_only") is not None:
        lo = summary["local_only"]
        rows = [("spectral radius of A0 (local loops on the coupled platform)", num(lo["spectral_radius"]), "at T0"),
                ("decay rate", num(lo["decay_rate"]), "1/s"), ("stable", flag(lo["stable"]), "")]
        if lo.get("load_offset_gap_m") is not None and lo["load_offset_gap_m"].value is not None:
            for name, g in zip(names, lo["load_offset_gap_m"].elements()):
                rows.append((f"static gap offset under the load, {name}", num(g, scale=1e3), "mm"))
        blocks.append(kv("Local-only analysis (design_local.json)", rows))
    return {"id": "local", "title": "Local level (fast rate T0)", "blocks": blocks}


# --------------------------------------------------------------------------- remote


def _remote_matrices(h: H5View) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray], np.ndarray]:
    integral = bool(h.attr("remote", "integral").value)
    key_a, key_b = ("A_aug", "B_aug") if integral else ("A_star", "B_star")
    A = {int(d): np.asarray(h.data(f"remote/{key_a}/{d}").value) for d in h.keys(f"remote/{key_a}")}
    B = {int(d): np.asarray(h.data(f"remote/{key_b}/{d}").value) for d in h.keys(f"remote/{key_b}")}
    return A, B, np.asarray(h.data("remote/F").value)


def _generic_group(h: H5View, group: str, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """Every attribute and dataset of a group: scalars with their value, arrays with their shape."""
    rows: list[list[Markup]] = []
    for key, a in h.attrs(group):
        if key in skip:
            continue
        v = a
        if isinstance(a.value, str) and a.value[:1] in "[{":
            try:
                v = Val(json.loads(a.value), f"{a.src}#", True)
            except json.JSONDecodeError:
                pass
        rows.append([Markup(f"<code>@{escape(key)}</code>"), value(v), Markup(escape(UNITS.get(key, "")))])
    for key, kind, shape in h.members(group):
        if key in skip:
            continue
        if kind == "group":
            sub_members = h.members(f"{group}/{key}")
            desc = ", ".join(f"{k} {'×'.join(map(str, s))}" for k, _, s in sub_members)
            rows.append([Markup(f"<code>{escape(key)}/</code>"), Markup(f'<span class="note">{escape(desc)}</span>'),
                         Markup("")])
        elif shape == () or (len(shape) == 1 and shape[0] <= 8):
            rows.append([Markup(f"<code>{escape(key)}</code>"), value(h.data(f"{group}/{key}")),
                         Markup(escape(UNITS.get(key, "")))])
        else:
            rows.append([Markup(f"<code>{escape(key)}</code>"),
                         Markup(f'<span class="note">array {"×".join(map(str, shape))}</span>'), Markup("")])
    return table(f"Every field of /{group}", ["field", "value", "unit"], rows, cls="fields")


def remote_section(art: ArtefactDir) -> dict[str, Any] | None:
    parts = []
    for design_name, cert_name, summary_name, title in DESIGNS:
        h = art.h5(design_name)
        if h is None or not h.has("remote"):
            continue
        summary = art.json(summary_name)
        cert = art.json(cert_name)
        blocks: list[dict[str, Any]] = []
        rows = [("theta_max (largest certified, common gain)", num(h.attr("remote", "theta_max")), "1/s"),
                ("theta the written gain was designed at", num(h.data("remote/theta")), "1/s"),
                ("theta certified by the written gain", num(h.attr("remote", "theta_certified")), "1/s"),
                ("open loop (F = 0)", num(h.attr("remote", "theta_open_loop")), "1/s"),
                ("N, slow period T = N T0", num(h.data("remote/N")), ""),
                ("delays", value(h.data("remote/delays")), "T0"),
                ("remote integral action", flag(h.attr("remote", "integral")), "")]
        if summary is not None:
            rows += [("gain ‖F‖₂", num(summary["gain_norm"]), ""),
                     ("F shape", value(summary["F_shape"]), "")]
            off = summary.get("static_load_offset_m")
            if off is not None and off.value is not None:
                for d, z in off["hierarchical"].items():
                    rows.append((f"static load offset, d = {d}", num(z, scale=1e3), "mm"))
                rows.append(("static load offset, local only", num(off["local_only"], scale=1e3), "mm"))
        blocks.append(kv("Decay rate and gain", rows))
        per = h.attr_json("remote", "theta_per_delay")
        if per is not None and per.value:
            cap = summary.get("theta_per_delay_cap") if summary is not None else None
            trows = [[Markup(f"d = {escape(d)} alone"), num(v),
                      Markup("&ge; (search cap)") if cap is not None and cap.value is not None and v.value is not None
                      and v.value >= cap.value * (1 - 1e-9) else Markup("")] for d, v in per.items()]
            trows.append([Markup("<strong>common gain</strong>"), num(h.attr("remote", "theta_max")), Markup("")])
            blocks.append(table("θ_max against each delay's own limit [1/s]", ["", "θ", ""], trows))
            blocks.append(fig(figures.theta_figure(h.attr("remote", "theta_max").value, per.value,
                                                   h.data("remote/theta").value, h.attr("remote", "theta_open_loop").value,
                                                   f"theta-{design_name}"),
                              "Each delay's own certified rate beside the common gain's (one gain for every delay)."))
        if summary is not None and summary.get("per_delay_gain_radii") is not None and summary["per_delay_gain_radii"].value:
            pg = summary["per_delay_gain_radii"]
            ds = list(next(iter(pg.value.values())).keys())
            blocks.append(table("Spectral radius of each single-delay gain at every delay",
                                ["gain designed for"] + [f"at d = {d}" for d in ds],
                                [[Markup(f"d = {escape(k)}")] + [num(r[d]) for d in ds] for k, r in pg.items()],
                                note="≥ 1: that gain is unstable at that delay."))
        A, B, F = _remote_matrices(h)
        eigs = {d: np.linalg.eigvals(A[d] - B[d] @ F) for d in sorted(A)}
        T = h.attr("remote", "T0").value * h.data("remote/N").value
        radius = math.exp(-h.data("remote/theta").value * T)
        if cert is not None:
            sr = [c for c in cert["checks"].elements() if c["name"].value == "spectral_radius"]
            if sr:
                radius = sr[0]["numbers"]["bound"].value
                rr = sr[0]["numbers"]["radii"]
                blocks.append(table("Closed-loop spectral radius per delay (certificate)",
                                    ["delay", "ρ(A*(d) − B*(d) F)", "bound exp(−θT)"],
                                    [[Markup(f"d = {escape(d)}"), num(r, 6), num(sr[0]["numbers"]["bound"], 6)]
                                     for d, r in rr.items()]))
        blocks.append(fig(figures.eigenvalue_figure(eigs, radius, f"closed-loop eigenvalues, {design_name}",
                                                    f"eig-{design_name}"),
                          Markup("Eigenvalues of A*(d) − B*(d) F for every delay of the grid, from the stored lifted "
                                 "models and gain, inside the circle of radius exp(−θT).")))
        if summary is not None and summary.get("tradeoff") is not None and summary["tradeoff"].value:
            tr = summary["tradeoff"]
            if all("gamma_m" in r.value for r in tr.elements()):
                # the deployable design's Pareto table (remote.stage.deployable_tradeoff)
                # gamma_m null: no deployable gain at that rate (the solve failed or its gain failed the check)
                def none(r: Val) -> list[Markup]:
                    why = ("no deployable gain at this rate" if r.value.get("solved", True) else
                           "none: above a rate with no deployable gain (not solved)")
                    return [Markup(f'<span class="na" data-src="{escape(r["gamma_m"].src)}" data-null="1">'
                                   f'{why}</span>')] + \
                        [Markup(f'<span class="na">{NOT_APPLICABLE}</span>')] * 4

                rows_t = [[num(r["theta"])] + (none(r) if r["gamma_m"].value is None else
                                               [num(r["gamma_m"], scale=1e3), num(r["gain_norm"]),
                                                num(r["static_load_offset_m"], scale=1e3),
                                                num(r["amplitude_margin"], scale=1e2),
                                                num(r["robust_share"], scale=1e2)]) for r in tr.elements()]
                blocks.append(table("Trade-off: deployable gains at other rates, attenuation relaxed "
                                    "(design_remote.json)",
                                    ["θ [1/s]", "γ [mm]", "‖F‖₂", "static offset [mm]", "headroom [%]",
                                     "robust share [%]"], rows_t))
            else:
                rows_t = [[num(r["theta"]), num(r["gain_norm"]), num(r["max_spectral_radius"]),
                           num(r["static_load_offset_m"], scale=1e3)] for r in tr.elements()]
                blocks.append(table("Trade-off: certified gains at other rates (design_remote.json)",
                                    ["θ [1/s]", "‖F‖₂", "max ρ", "static offset [mm]"], rows_t))
            blocks.append(fig(figures.tradeoff_figure(tr.value, h.data("remote/theta").value, f"tradeoff-{design_name}"),
                              "Gain norm (left axis) and static offset under the load (right axis) of the certified "
                              "gain designed at each rate; the dashed line is the written design."))
        if h.has("kalman"):
            C = np.asarray(h.data("kalman/C").value)
            decay = {}
            for d in h.keys("kalman/L"):
                L = np.asarray(h.data(f"kalman/L/{d}").value)
                Ad = np.asarray(h.data(f"remote/A_star/{d}").value)
                Phi = (np.eye(Ad.shape[0]) - L @ C) @ Ad
                M = np.eye(Ad.shape[0])
                norms = [1.0]
                for _ in range(KALMAN_DECAY_STEPS):
                    M = Phi @ M
                    norms.append(float(np.linalg.norm(M, 2)))
                decay[int(d)] = np.array(norms)
            blocks.append(fig(figures.kalman_figure(decay, T, f"kalman-{design_name}"),
                              "Prediction-error dynamics e⁺ = (I − L_d C) A*(d) e of the nonstationary Kalman "
                              "predictor with the stored gains, for each delay held constant."))
            if cert is not None:
                ob = [c for c in cert["checks"].elements() if c["name"].value == "observer"]
                if ob and ob[0]["numbers"].get("estimator_radii") is not None:
                    blocks.append(table("Estimator spectral radius per delay (certificate, observer check)",
                                        ["delay", "ρ((I − L C) A*(d))"],
                                        [[Markup(f"d = {escape(d)}"), num(r, 6)]
                                         for d, r in ob[0]["numbers"]["estimator_radii"].items()]))
        blocks.append(_generic_group(h, "remote"))
        parts.append(sub(f"{design_name}: remote level {title}", blocks, sid=f"remote-{design_name.split('.')[0]}"))
    if not parts:
        return None
    return {"id": "remote", "title": "Remote level (slow rate T = N T0)", "blocks": parts}


# --------------------------------------------------------------------------- certificates


def _robust_bracket(cert: Any) -> list[dict[str, Any]]:
    """The robust check's bracket [k_proven, k_unstable] and its destabilising vector, as tables."""
    rb = [c for c in cert["checks"].elements() if c["name"].value == "robust"]
    if not rb or rb[0]["numbers"].get("k_proven") is None:
        return []
    n = rb[0]["numbers"]
    out = [kv("Robust stability margin of the deployed loop over the box ±k·σ (robust check: k_proven proven "
              "in ball arithmetic, k_unstable by counterexample)",
              [("k_proven", num(n["k_proven"], 6), "σ"), ("k_unstable", value(n["k_unstable"], 6), "σ"),
               ("k_unstable / k_proven", value(n["bracket_ratio"], 6), ""),
               ("sub-boxes", num(n["sub_boxes"]), ""),
               ("Lyapunov function", value(n.get("certificate_kind")), ""),
               ("parameter-dependent certificate", value(n.get("affine_certificate")), ""),
               ("vacuous", value(n["vacuous"]), ""),
               ("unstable delay sequence", value(n["unstable_delay_sequence"]), ""),
               ("growth per period", value(n["unstable_growth_per_period"], 6), "")])]
    if n.get("unstable_factors") is not None and n["unstable_factors"].value:
        out.append(table("Destabilising parameter vector (factors on the nominal values)", ["parameter", "factor"],
                         [[Markup(escape(k)), num(v, 6)] for k, v in n["unstable_factors"].items()]))
    return out


def certificate_section(art: ArtefactDir) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
    parts = []
    verdicts = []
    for cert_name in sorted(set(art.glob("*certificate.json"))):
        cert = art.json(cert_name)
        if cert is None or cert.get("verdict") is None:
            continue
        verdict = cert["verdict"]
        passed = bool(verdict["passed"].value)
        verdicts.append({"name": cert_name, "passed": passed, "flag": flag(verdict["passed"], "PASS", "FAIL")})
        blocks: list[dict[str, Any]] = []
        rows = [("verdict", flag(verdict["passed"], "PASS", "FAIL"), ""),
                ("failed required checks", value(verdict["failed_required"]), ""),
                ("missing required checks", value(verdict["missing_required"]), "")]
        for k, c in cert["claim"].items():
            rows.append((f"claim: {k}", value(c), UNITS.get(k.replace("_per_s", ""), "s" if k == "T_s" else "")))
        hashes = cert["hashes"]
        for k, c in hashes.items():
            if isinstance(c.value, str):
                rows.append((k, text(c, code=True), ""))
            elif c.value:
                rows.append((k, value(c), ""))
        rows += [("schema version", num(cert["schema_version"]), ""),
                 ("maglevctl version", text(cert["maglevctl_version"]), "")]
        blocks.append(kv(None, rows))
        blocks += _robust_bracket(cert)
        cards = []
        for c in cert["checks"].elements():
            nums = [(k, value(v, 6)) for k, v in c["numbers"].items()]
            tols = [(k, value(v, 6)) for k, v in c["tolerances"].items()]
            cards.append({"name": text(c["name"]), "passed": bool(c["passed"].value), "verdict": flag(c["passed"], "PASS", "FAIL"),
                          "required": flag(c["required"], "required", "informational"), "method": text(c["method"]),
                          "numbers": nums, "tolerances": tols})
        blocks.append(block("checks", cards=cards))
        parts.append(sub(f"{cert_name}", blocks, sid=f"cert-{cert_name.split('.')[0]}"))
    if not parts:
        return None, verdicts
    return {"id": "certificate", "title": "Certificates", "blocks": parts}, verdicts


# --------------------------------------------------------------------------- simulations


def _variant(h: H5View, label: str, T: float | None) -> dict[str, Any]:
    g = f"variants/{label}"
    fall = h.attr(g, "fall_time_s").value
    return {"label": label, "time": h.data(f"{g}/time").value, "z": np.asarray(h.data(f"{g}/states").value)[:, _z_index(h, g)],
            "controls": h.data(f"{g}/controls").value, "references": h.data(f"{g}/references").value,
            "delays": h.data(f"{g}/delays").value, "T": T,
            "fall": None if fall is None or not np.isfinite(fall) else fall}


def _z_index(h: H5View, g: str) -> int:
    names = json.loads(h.attr(f"{g}/states", "state_names").value)
    return names.index("z")


def _events(h: H5View, g: str) -> list[tuple[float, str]]:
    ev = h.data(f"{g}/events").value
    return [(float(t), (n.decode() if isinstance(n, bytes) else str(n))) for t, n in ev]


def simulation_section(art: ArtefactDir) -> dict[str, Any] | None:
    parts = []
    spec_h = _first_design(art)
    for rel in art.glob("traces/*.h5"):
        h = art.h5(rel)
        if h is None or not h.has("variants"):
            continue
        labels = h.keys("variants")
        scenario = h.attr("", "scenario")
        rows = [("scenario", text(scenario), ""), ("plant", text(h.attr("", "plant_name")), ""),
                ("plant model", text(h.attr("", "plant_model")), ""), ("seed", num(h.attr("", "seed")), ""),
                ("duration", num(h.attr("", "duration_s")), "s"),
                ("agrees with the published experiment", flag(h.attr("", "agrees_with_paper")), "")]
        notes = h.attr_json("", "notes")
        blocks: list[dict[str, Any]] = [kv(None, rows)]
        vt = []
        for lab in labels:
            g = f"variants/{lab}"
            vt.append([Markup(escape(lab)), text(h.attr(g, "role")), flag(h.attr(g, "stays_up")),
                       num(h.attr(g, "fall_time_s")), num(h.attr(g, "peak_position_error_m"), scale=1e3),
                       num(h.attr(g, "final_position_error_m"), scale=1e3),
                       num(h.attr(g, "predicted_offset_m"), scale=1e3)])
        blocks.append(table("Outcome per variant", ["variant", "role", "stays up", "fall time [s]", "peak |z| [mm]",
                                                     "final z [mm]", "linear prediction [mm]"], vt))
        if notes is not None and notes.value:
            blocks.append(para(Markup("<ul class='notes'>") + Markup("").join(
                Markup(f"<li>{text(n)}</li>") for n in notes.elements()) + Markup("</ul>")))
        T = h.attr("", "T0").value * h.attr("", "N").value
        variants = [_variant(h, lab, T) for lab in labels]
        events = _events(h, f"variants/{labels[0]}")
        n = np.asarray(variants[0]["controls"]).shape[1]
        actuators, limits = [f"u{j + 1}" for j in range(n)], [None] * n
        if spec_h is not None and h.attr("", "plant_sha256").value == spec_h.attr("", "plant_sha256").value:
            spec = spec_h.data_json("plant/spec_resolved_json")
            actuators = [a["name"].value for a in spec["actuators"].elements()]
            limits = [a.value.get("voltage_limit") for a in spec["actuators"].elements()]
        elif scenario.value == "single":
            actuators = ["maglev"]
        title = f"{scenario.value} ({h.attr('', 'plant_name').value})"
        blocks.append(fig(figures.trace_figure(title, variants, events, actuators, limits, f"trace-{scenario.value}"),
                          Markup("Centre-of-mass position error of every variant; coil voltage of every actuator "
                                 "(every variant, dashed: the amplifier limit); for the remote level its references "
                                 "and the network delay of each period. Dotted: " +
                                 ", ".join(f"{escape(nm)} at {t:g} s" for t, nm in events) + ".")))
        if h.has("monte_carlo"):
            mc = "monte_carlo"
            series = {}
            for key, label in (("peak_position_error_m", "peak |z| [mm]"), ("final_position_error_m", "final z [mm]"),
                               ("fall_time_s", "fall time [s]")):
                if h.has(f"{mc}/{key}"):
                    data = np.asarray(h.data(f"{mc}/{key}").value, dtype=float)
                    series[label] = data * (1e3 if key.endswith("_m") else 1.0)
            blocks.append(kv("Monte Carlo", [("runs", num(h.attr(mc, "runs")), ""), ("seed", num(h.attr(mc, "seed")), ""),
                                             ("share that stays up", num(h.attr(mc, "stays_up_share"), scale=100.0), "%"),
                                             ("parameter spreads", value(h.attr_json(mc, "uncertainty")), "")]))
            blocks.append(fig(figures.histogram_figure(series, f"Monte Carlo: {scenario.value}", f"mc-{scenario.value}"),
                              "Histograms over the Monte Carlo runs (falls excluded from the error panels)."))
        parts.append(sub(f"{rel}", blocks, sid=f"sim-{scenario.value}"))
    if not parts:
        return None
    return {"id": "simulations", "title": "Simulations", "blocks": parts}


# --------------------------------------------------------------------------- artefacts


def artefacts_section(art: ArtefactDir, exclude: tuple[str, ...]) -> dict[str, Any]:
    rows = [[Markup(f"<code>{escape(rel)}</code>"), Markup(f'<span class="num" data-file="{escape(rel)}" '
                                                          f'data-size="{size}">{size:,}</span>'),
             Markup(f'<code class="hash" data-file="{escape(rel)}">{sha}</code>')]
            for rel, size, sha in art.files(exclude=exclude)]
    return {"id": "artefacts", "title": "Generated artefacts",
            "blocks": [table(None, ["file", "bytes", "sha256"], rows, cls="files")]}


# --------------------------------------------------------------------------- page


def build_page(root: Path, reproduction: bool | None = None, exclude: tuple[str, ...] = ()) -> dict[str, Any]:
    """The page's context: title, verdict banner, sections (see ``templates/report.html.j2``).

    ``reproduction``: include the reproduction of the paper (None: when the
    build's plant is one the paper's values name).
    """
    art = ArtefactDir(root)
    # Every HDF5 artefact the page reads is opened (and read whole) before any section is drawn, so that
    # a corrupt file is refused at once rather than after the figures; the forked workers inherit the views.
    for rel in [name for name, *_ in DESIGNS] + art.glob("traces/*.h5"):
        art.h5(rel)
    # The sections with figures take most of the page's time (matplotlib): they are built in forked
    # workers, each exactly as in a serial loop (maglevctl.domain.parallel), and kept in page order.
    built = dict(zip(("plant", "local", "remote", "simulation"),
                     fork_map(lambda build: build(art), (plant_section, local_section, remote_section,
                                                         simulation_section), default_workers())))
    sections = [s for s in (built["plant"], built["local"], built["remote"]) if s is not None]
    cert, verdicts = certificate_section(art)
    if cert is not None:
        sections.append(cert)
    if built["simulation"] is not None:
        sections.append(built["simulation"])
    rep = reproduction_section(art, reproduction)
    if rep is not None:
        sections.append(rep)
    sections.append(artefacts_section(art, exclude))
    h = _first_design(art)
    check = art.json("check.json")
    name = h.attr("", "plant_name") if h is not None else (check["name"] if check is not None else None)
    sha = h.attr("", "plant_sha256") if h is not None else (check["plant_sha256"] if check is not None else None)
    passed = bool(verdicts) and all(v["passed"] for v in verdicts)
    return {
        "title": f"Design review: {name.value if name is not None else root.name}",
        "plant_name": text(name) if name is not None else Markup("&mdash;"),
        "plant_sha": text(sha, code=True) if sha is not None else Markup("&mdash;"),
        "version": __version__,
        "verdicts": verdicts,
        "passed": passed,
        "banner": ("PASS" if passed else "FAIL") if verdicts else "NO CERTIFICATE",
        "sections": sections,
    }


def render_page(context: dict[str, Any]) -> str:
    """The page as HTML text (Jinja2, the ``report.html.j2`` template)."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(template_dir())), autoescape=True,
                             trim_blocks=True, lstrip_blocks=True, undefined=jinja2.StrictUndefined)
    return env.get_template("report.html.j2").render(**context)
