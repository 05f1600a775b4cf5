"""The paper reproduced item by item: its printed values beside ours, the difference, and why.

The paper's values live in ``plants/reference/paper_values.yaml`` (with their
equation or experiment number); ours are read from a build directory's
artefacts.  One row-builder per item id; each row names the computation
that backs its reason.  The same rows render into the report's section and
into ``docs/reproduction.md`` (:func:`reproduction_markdown`).
"""

from __future__ import annotations

import hashlib
import html
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from markupsafe import Markup, escape
from scipy.stats import chi2 as chi2_dist
import yaml

from maglevctl.domain.errors import InputFileError
from maglevctl.io.specs import load_spec_file
from maglevctl.domain.spec.model import PlantSpec
from maglevctl.io.design_h5 import read_design
from maglevctl.local.design import actuator_discrete_model
from maglevctl.report import paper as pv
from maglevctl.report.artefacts import ArtefactDir
from maglevctl.report.blocks import fig, table
from maglevctl.report.fmt import derived, flag, num, poles, text
# An offset counts as removed below this fraction of the comparison's final
# error (the simulator's threshold, applied here to the final errors).
from maglevctl.simulate.scenarios import OFFSET_REMOVED_FRACTION, scenario_of

#: Where the paper's printed values are kept (a source checkout; a wheel has no plants/).
PAPER_VALUES = Path(__file__).resolve().parents[2] / "plants" / "reference" / "paper_values.yaml"

def load_paper_values(path: Path = PAPER_VALUES) -> dict[str, Any]:
    """The paper's printed values (``items`` by id, plus ``source``)."""
    if not path.is_file():
        raise InputFileError(f"{path}: no such file (the paper's printed values ship in a source checkout's plants/reference/)")
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    return {"source": data["source"], "items": {it["id"]: it for it in data["items"]}, "path": path}


def _row(item: dict[str, Any], ours: Markup, paper: Markup, diff: Markup, reason: Markup,
         computation: str) -> dict[str, Any]:
    return {"id": item["id"], "result": item["result"], "provenance": item["provenance"], "paper": paper, "ours": ours,
            "difference": diff, "reason": reason, "computation": computation}


# --------------------------------------------------------------------------- rows


#: Results of the rows' heavier computations (the margin tables, the designs at 5 and 20 ms), by what they
#: depend on: the design file's bytes.  A page and docs/reproduction.md of one build reuse them; bounded.
_COMPUTED: dict[tuple[str, str], Any] = {}
_COMPUTED_MAX = 16


def _computed(art: ArtefactDir, rel: str, kind: str, make: Callable[[], Any]) -> Any:
    key = (kind, hashlib.sha256((art.root / rel).read_bytes()).hexdigest())
    if key not in _COMPUTED:
        if len(_COMPUTED) >= _COMPUTED_MAX:
            _COMPUTED.pop(next(iter(_COMPUTED)))
        _COMPUTED[key] = make()
    return _COMPUTED[key]


def _design_and_spec(art: ArtefactDir, rel: str) -> tuple[Any, Any] | None:
    """The design in ``rel`` and the spec it was made from (its resolved copy), or None when absent."""
    if not art.exists(rel):
        return None

    def make() -> tuple[Any, Any]:
        design = read_design(art.root / rel)
        return design, PlantSpec.model_validate_json(design.plant_json)

    return _computed(art, rel, "design", make)


def _roots(values: Any, how: str) -> Markup:
    """Roots (each conjugate pair once) as derived numbers."""
    parts = []
    for z in sorted((complex(v) for v in values), key=lambda c: (c.real, c.imag)):
        if z.imag < -1e-12:
            continue
        parts.append(derived(z.real, how) if abs(z.imag) < 1e-12 else
                     Markup(f"{derived(z.real, how)} &plusmn; {derived(abs(z.imag), how)}j"))
    return Markup(", ").join(parts)


def _printed_zpk(printed: dict[str, Any]) -> Markup:
    def show(vals: Any) -> str:
        out = []
        for v in pv.roots(vals):
            if v.imag < 0:
                continue
            out.append(f"{v.real:g}" if v.imag == 0 else f"{v.real:g} ± {v.imag:g}j")
        return ", ".join(out)

    return Markup(f"order {printed['order']}: gain {printed['gain']:g}, zeros {escape(show(printed['zeros']))}; "
                  f"poles {escape(show(printed['poles']))}")


def _nearest_distance(a: Any, b: Any) -> float:
    """Largest distance from a root of ``a`` to its nearest root of ``b``."""
    return max(min(abs(x - y) for y in b) for x in a)


def _sign_text(c: Any) -> Markup:
    return Markup(f"ρ = {derived(c.rho_minus, 'spectral radius of ' + c.actuator + chr(39) + 's ZOH model closed with v = -G_R e')}"
                  f" with v = −G_R e, {derived(c.rho_plus, 'spectral radius with v = +G_R e')} with v = +G_R e")


def _local_rows(art: ArtefactDir, item: dict[str, Any], build: str, label: str) -> list[dict[str, Any]]:
    printed = item["printed"]
    paper = _printed_zpk(printed)
    got = _design_and_spec(art, f"{build}design.h5")
    summary = art.json(f"{build}design_local.json")
    if got is None or summary is None:
        return [_row(item, Markup(f'<span class="na">not in this build ({escape(build)}design.h5 absent)</span>'),
                     paper, Markup("&mdash;"), Markup("&mdash;"), "none")]
    design, spec = got
    checks = pv.sign_checks(spec, printed)
    sign = pv.stabilising_sign(checks)
    p_zeros, p_poles = pv.roots(printed["zeros"]), pv.roots(printed["poles"])
    rows = []
    for i, (c, chk) in enumerate(zip(design.local, checks)):
        gain, zs, ps = pv.zpk_of((c.A, c.B, c.C, c.D), c.T0)
        where = f"{build}design.h5 /local/{c.name}"
        ours = Markup(f"{escape(c.name)}: order {c.order}, γ {derived(c.gamma, 'gamma attribute of ' + where)}; gain "
                      f"{derived(gain, 'leading-coefficient ratio of the transfer function of ' + where)}, zeros "
                      f"{_roots(zs, 'zeros of ' + where)}; poles {_roots(ps, 'poles of ' + where)}")
        diffs = [Markup(f"gain: |ours| / printed = {derived(abs(gain) / printed['gain'], '|our gain| / printed gain')}, "
                        f"opposite signs" if gain * printed["gain"] < 0 else "same sign"),
                 Markup(f"largest distance of a printed zero to ours {derived(_nearest_distance(p_zeros, zs), 'max over printed zeros of the distance to the nearest zero of ' + where)}, "
                        f"of a printed pole to ours {derived(_nearest_distance(p_poles, ps), 'max over printed poles of the distance to the nearest pole of ' + where)}")]
        reasons = [Markup(f"sign convention: on {escape(chk.actuator)}'s ZOH model at T0 the printed G_R gives ")
                   + _sign_text(chk)
                   + Markup(("; so the printed G_R is stabilising as v = −G_R e, i.e. u = G_R (y − r) with e = y − r "
                             "(ours: v = K e, e = r − y, K = −G_R)") if chk.stabilising_sign == -1 else
                            "; v = +G_R e stabilises" if chk.stabilising_sign == 1 else "; neither sign alone stabilises"),
                   Markup(f"printed zeros (other than −1) that are poles of {escape(chk.actuator)}'s model within "
                          f"{pv.ZERO_MATCH:g}: {derived(chk.zeros_matched, 'count of printed zeros within ' + str(pv.ZERO_MATCH) + ' of an eigenvalue of the actuator model')} "
                          f"of {chk.zeros_total} (the H-infinity controller cancels the stable plant poles, so the "
                          "matching maglev is the one the printed controller was designed for)")]
        if "integrator_pole" in printed or "transient_s" in printed:
            reasons.extend(_integral_reasons(printed, spec, c, zs, ps, where))
        rows.append(_row(item, ours, paper, Markup("; ").join(diffs), Markup("<br>").join(reasons),
                         f"{where} ({label}); printed {item['provenance']} closed with each actuator's ZOH model"))
    best = [c.actuator for c in checks if c.zeros_matched == max(k.zeros_matched for k in checks)]
    if sign is not None and rows:
        rows[0]["reason"] += Markup(f"<br>the printed controller's zeros match {escape(', '.join(best))} of this spec "
                                    f"best; v = {'−' if sign < 0 else '+'}G_R e stabilises every actuator's model")
    return rows


def _integral_reasons(printed: dict[str, Any], spec: Any, c: Any, zs: Any, ps: Any, where: str) -> list[Markup]:
    num, den = pv.printed_tf(printed)
    index = [a.name for a in spec.actuators].index(c.name)
    G = actuator_discrete_model(spec, index)
    ours = pv.slow_mode(G, (c.A, c.B, c.C, c.D))
    theirs = pv.slow_mode(G, pv.canonical(num, den, -1.0))
    near_pole = min(ps, key=lambda p: abs(p - 1))
    near_zero = min((z for z in zs if abs(z.imag) < 1e-12), key=lambda z: abs(z - 1))
    p_zero = min((z for z in pv.roots(printed["zeros"]) if abs(z.imag) < 1e-12), key=lambda z: abs(z - 1))
    out = [Markup(f"integrator: printed pole at z = 1 exactly and zero at {p_zero.real:g}; ours pole at "
                  f"{derived(near_pole.real, 'pole of ' + where + ' nearest 1', digits=6)} (the weight's pole) and zero at "
                  f"{derived(near_zero.real, 'real zero of ' + where + ' nearest 1', digits=6)}")]
    if "transient_s" in printed:
        how = f"dominant eigenvalue of {c.name}'s ZOH model closed with"
        out.append(Markup(
            f"slow mode on {escape(c.name)}'s model: printed (32) (v = −G_R e) |p| = "
            f"{derived(abs(theirs.pole), how + ' the printed (32)')}, τ = {derived(theirs.tau_s, '-T0 / ln|p|')} s, "
            f"down to 2 % in {derived(theirs.settle_2pc_s, 'ln(50) tau')} s against the printed "
            f"{printed['transient_s']:g}-s transient; ours |p| = {derived(abs(ours.pole), how + ' our controller', digits=6)}, "
            f"τ = {derived(ours.tau_s, '-T0 / ln|p|')} s, 2 % in {derived(ours.settle_2pc_s, 'ln(50) tau')} s "
            f"({derived(ours.tau_s / theirs.tau_s, 'our tau / printed tau')} × slower: our integrator's zero sits "
            "nearer 1 than the printed 0.99)"))
    return out


def row_local_constant(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    return _local_rows(art, item, "", "the rig's spec, constant weights")


def row_local_integral(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    rows = _local_rows(art, item, "single/", "the single-maglev spec with the integral weight")
    rig = _design_and_spec(art, "design.h5")
    if rig is not None and rows:
        checks = pv.sign_checks(rig[1], item["printed"])
        best = max(c.zeros_matched for c in checks)
        names = ", ".join(c.actuator for c in checks if c.zeros_matched == best)
        rows[0]["reason"] += Markup(
            f"<br>on the rig's spec (design.h5) the printed zeros match {escape(names)} best "
            f"({derived(best, 'count of printed zeros within ' + str(pv.ZERO_MATCH) + ' of a pole of the actuator model')} "
            f"of {checks[0].zeros_total}): (32) is not maglev 1's controller, which the single-maglev spec designs")
    return rows


def _csv(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", ndmin=2)


def row_coupled_model(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    ref = ctx["values_path"].parent
    A = _csv(ref / item["printed"]["csv_A"])
    C = _csv(ref / item["printed"]["csv_C"])
    eig = np.sort_complex(np.linalg.eigvals(A))
    src_a = f"plants/reference/{item['printed']['csv_A']}"
    paper_unstable = int(np.sum(eig.real > 0))
    smallest = float(np.min(np.abs(eig)))
    paper = Markup(f"{A.shape[0]} states; eigenvalues: ") + Markup(", ").join(
        derived(complex(e).real, f"eigenvalues of {src_a}") if abs(e.imag) < 1e-12 else
        Markup(f"{derived(e.real, 'eigenvalues of ' + src_a)} &plusmn; {derived(abs(e.imag), 'eigenvalues of ' + src_a)}j")
        for e in eig if e.imag >= -1e-12) + Markup(" 1/s")
    check = art.json("check.json")
    if check is None:
        return [_row(item, Markup('<span class="na">check.json absent</span>'), paper, Markup("&mdash;"),
                     Markup("&mdash;"), "none")]
    ours = Markup(f"{num(check['n_states'])} states ({text(check['model'])}); eigenvalues: {poles(check['platform_poles'])} 1/s")
    ours_unstable = len(check["unstable_poles"].value)
    diff = Markup(f"unstable poles: paper {derived(paper_unstable, 'eigenvalues of ' + src_a + ' with Re > 0')}, ours "
                  f"{derived(ours_unstable, 'number of entries of ' + check['unstable_poles'].src)}; smallest |eigenvalue| of "
                  f"(14): {derived(smallest, 'min |eigenvalue| of ' + src_a)} 1/s (a pole at 0 where ours has the "
                  "unstable heave pole)")
    reasons = []
    # State order (I1..In, z, z', alpha, alpha', beta, beta').
    n_act = C.shape[0]
    alpha = n_act + 2
    z = n_act
    zdd_row = n_act + 1
    s_alpha = float(C[:, alpha].sum())
    reasons.append(Markup(f"(a) the printed sensor map's α-coefficients sum to "
                          f"{derived(s_alpha, 'sum of column alpha of plants/reference/' + item['printed']['csv_C'])} "
                          "V/rad; a triangle centred on its centre of mass needs 0 (maglev 3's sign)"))
    h = None
    for name in ("design.h5", "design_integral.h5"):
        h = art.h5(name)
        if h is not None:
            break
    heave = float(A[zdd_row, z])
    if h is not None:
        spec = h.data_json("plant/spec_resolved_json")
        k2 = sum(a["K2"].value for a in spec["actuators"].elements())
        mass = spec["platform"]["mass"].value
        reasons.append(Markup(
            f"(b) (14) drops the heave stiffness: its z̈ row has z-coefficient "
            f"{derived(heave, 'entry (z-dot row, z column) of ' + src_a)}, the force law f = K1 I + K2 z_i gives "
            f"Σ K2 / M = {derived(k2 / mass, 'sum of K2 over the actuators / platform mass, spec in ' + h.rel)} 1/s²; "
            "hence the pole at 0"))
    return [_row(item, ours, paper, diff, Markup("<br>").join(reasons),
                 f"eigenvalues of {src_a}; column sum of its C; check.json platform_poles")]


def _trace(art: ArtefactDir, scenario: str) -> tuple[Any, str] | None:
    """The traces file of a scenario and the variant that is its subject; the local-only variant of the
    hierarchical scenario stands in for a missing local-only run (same platform, load, noise).
    ``scenario`` may be the paper's experiment name (:data:`maglevctl.simulate.scenarios.PAPER_NAMES`)."""
    scenario = scenario_of(scenario)
    h = art.h5(f"traces/{scenario}.h5")
    if h is not None:
        return h, h.keys("variants")[0]
    if scenario == "local-only":
        h = art.h5("traces/hierarchical.h5")
        if h is not None and "local-only" in h.keys("variants"):
            return h, "local-only"
    return None


def _load_time(h: Any, variant: str) -> float | None:
    ev = h.data(f"variants/{variant}/events").value
    for t, n in ev:
        if (n.decode() if isinstance(n, bytes) else str(n)) == "load placed":
            return float(t)
    return None


def _integrator_time_constant(art: ArtefactDir) -> tuple[Markup, float] | None:
    """Time constant of the single design's pole nearest z = 1 (the approximate integrator), -T0 / ln p."""
    summary = art.json("single/design_local.json")
    if summary is None:
        return None
    a = summary["actuators"].elements()[0]
    ps = [complex(*p) if isinstance(p, list) else complex(p) for p in a["poles"].value]
    p = max((q for q in ps if abs(q.imag) < 1e-12 and 0 < q.real < 1), key=lambda q: q.real, default=None)
    if p is None:
        return None
    tau = -summary["T0"].value / math.log(p.real)
    return derived(tau, f"-T0 / ln(p) for the pole p nearest 1 in {a['poles'].src}"), tau


def _experiment_rows(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    printed = item["printed"]
    paper_parts = [Markup("stays up" if printed["stays_up"] else "falls")]
    if "fall_after_load_s" in printed:
        paper_parts.append(Markup(f"about {printed['fall_after_load_s']:g} s after the load"))
    if "offset_removed" in printed:
        paper_parts.append(Markup("offset removed" if printed["offset_removed"] else "with an offset"))
    paper = Markup(", ").join(paper_parts)
    got = _trace(art, item["scenario"])
    if got is None:
        return [_row(item, Markup(f'<span class="na">not simulated in this build (traces/{escape(item["scenario"])}.h5 '
                                  "absent)</span>"), paper, Markup("&mdash;"), Markup("&mdash;"), "none")]
    h, v = got
    g = f"variants/{v}"
    subject = h.keys("variants")[0] == v
    up = h.attr(g, "stays_up")
    final = h.attr(g, "final_position_error_m")
    ours = Markup(f"{flag(up, 'stays up', 'falls')} (variant “{escape(v)}” of {escape(h.rel)}); final error "
                  f"{num(final, scale=1e3)} mm, linear static prediction {num(h.attr(g, 'predicted_offset_m'), scale=1e3)} mm")
    fall = h.attr(g, "fall_time_s")
    t_load = _load_time(h, v)
    if not up.value and t_load is not None:
        ours += Markup(f"; falls {derived(fall.value - t_load, 'fall_time_s - load time in ' + h.rel)} s after the load")
    diffs, reasons = [], []
    same_up = bool(up.value) == printed["stays_up"]
    diffs.append(Markup("stays up in both" if same_up and up.value else "falls in both" if same_up
                        else "the outcome differs"))
    if subject:
        diffs.append(Markup(f"the simulator's comparison with the published outcome: "
                            f"{flag(h.attr('', 'agrees_with_paper'), 'agrees', 'disagrees')}"))
    if not up.value and "fall_after_load_s" in printed and t_load is not None:
        diffs.append(Markup(f"falls {derived(fall.value - t_load - printed['fall_after_load_s'], 'our fall delay minus the printed one')} s later"))
    comp = [lab for lab in h.keys("variants") if lab != v]
    if "offset_removed" in printed and up.value and comp:
        cfinal = h.attr(f"variants/{comp[0]}", "final_position_error_m")
        ratio = abs(final.value) / abs(cfinal.value) if cfinal.value else math.inf
        diffs.append(Markup(f"final error {derived(ratio, f'|final error| / |final error of {comp[0]}| in {h.rel}')} "
                            f"× that of “{escape(comp[0])}” (removed: below {OFFSET_REMOVED_FRACTION:g})"))
        removed = ratio < OFFSET_REMOVED_FRACTION
        if removed != printed["offset_removed"] and scenario_of(item["scenario"]) == "single":
            tc = _integrator_time_constant(art)
            cpred = h.attr(f"variants/{comp[0]}", "predicted_offset_m")
            pred = h.attr(g, "predicted_offset_m")
            text_ = Markup(f"the integral weight's pole is not at 1: the linear static offset is "
                           f"{derived(abs(pred.value) / abs(cpred.value), 'ratio of the predicted_offset_m of the two variants in ' + h.rel)} "
                           "× that of W1 = 1 (removed at steady state)")
            if tc is not None and t_load is not None:
                text_ += Markup(f", but its time constant is {tc[0]} s against "
                                f"{derived(h.attr('', 'duration_s').value - t_load, 'duration_s - load time in ' + h.rel)} s "
                                "simulated after the load: the removal is still under way when the run ends")
            reasons.append(text_)
    if not same_up and not printed["stays_up"] and scenario_of(item["scenario"]) == "local-only":
        lo = art.json("design_local.json")
        if lo is not None:
            reasons.append(Markup(
                f"the consistent model's local-only loop is stable: ρ(A0) = {num(lo['local_only']['spectral_radius'])} "
                "&lt; 1 at T0 (design_local.json); the rig's coupling differs from the model (row “equation (14)”)"))
    if not same_up and not printed["stays_up"] and scenario_of(item["scenario"]) in ("local-only", "local-only-integral"):
        reason = _margin_reason(art, ctx, integral=scenario_of(item["scenario"]) == "local-only-integral")
        if reason is not None:
            reasons.append(reason)
    # A plant other than the paper's rig has no comparison with the published outcome (the attribute is absent).
    agrees = h.attr("", "agrees_with_paper")
    if subject and (not same_up or (agrees is not None and not agrees.value)):
        notes = h.attr_json("", "notes")
        for n in (notes.elements() if notes is not None else []):
            if not n.value.startswith(f"{v}:"):  # the simulator's explanations, not its restated outcome
                reasons.append(Markup(f"simulator: {text(n)}"))
    return [_row(item, ours, paper, Markup("; ").join(diffs),
                 Markup("<br>").join(reasons) if reasons else Markup("&mdash;"),
                 f"simulation {h.rel} (seeded), variant {v}")]


MARGINS_TITLE = "Destabilising margins of the local-only loop"


def _margins(art: ArtefactDir, ctx: dict[str, Any]) -> tuple[Any, list[Any], float | None] | None:
    """The margin tables of the rig's local-only loop (without, with the integral weight), and the printed
    (31)'s spectral radius on the printed model (14); cached per page."""
    if "margins" not in ctx:
        got = _design_and_spec(art, "design.h5")
        if got is None:
            ctx["margins"] = None
        else:
            design, spec = got
            ref = ctx["values_path"].parent
            item = ctx["items"].get("local_constant")

            def make() -> tuple[Any, list[Any], float | None]:
                tables = pv.margin_tables(spec, design.local, ref)
                rho14 = None
                if item is not None and spec.n_actuators == 3:
                    rho14 = pv.printed_on_printed_model(spec, item["printed"], ref)
                return spec, tables, rho14

            ctx["margins"] = _computed(art, "design.h5", f"margins {ref}", make)
    return ctx["margins"]


def _margin_reason(art: ArtefactDir, ctx: dict[str, Any], integral: bool) -> Markup | None:
    got = _margins(art, ctx)
    if got is None:
        return None
    _, tables, rho14 = got
    t = tables[1 if integral else 0]
    how = f"maglevctl.local.margins ({t.controllers}), table “{MARGINS_TITLE}”"
    parts = []
    small = t.smallest_parameter
    if small is not None:
        ties = [m for m in t.margins if m.kind == "relative" and m.value is not None
                and abs(abs(math.log1p(m.value)) - abs(math.log1p(small.value))) < 1e-3]
        parts.append(Markup("the smallest single parameter change that makes the local-only loop unstable with the "
                            "coin on: ") + Markup(" or ").join(
            Markup(f"{escape(m.candidate)} {derived(m.value * 100, how, digits=3)} %") for m in ties)
            + Markup(" (equal within the search's tolerance)" if len(ties) > 1 else ""))
    by = {m.candidate: m for m in t.margins}
    d = by.get("computation delay in the local loop")
    if d is not None:
        parts.append(Markup("a computation delay of up to one T0: " + ("stable" if d.value is None else "unstable from ")
                            + ("" if d.value is None else str(derived(d.value, how))) + (" T0" if d.value is not None else "")))
    b = by.get("sensor bandwidth (first-order lag)")
    if b is not None and b.value is not None:
        parts.append(Markup(f"a first-order sensor or amplifier lag with its corner below {derived(b.value, how)} Hz"))
    p = by.get("the printed model (14) instead of ours")
    if p is not None:
        parts.append(Markup(f"the printed model (14): ρ = {derived(p.value, how)} with our controllers"))
    if rho14 is not None and not integral:
        parts.append(Markup(f"the printed (31) on every maglev with the printed model (14): ρ = "
                            f"{derived(rho14, 'spectral radius of the local-only loop of the printed (31) (v = -G_R e) with the printed model (14)')}"
                            f" ({'unstable: with these the local level alone would fall, as the rig did' if rho14 >= 1 else 'stable'})"))
    return Markup("destabilising margins (table “" + MARGINS_TITLE + "”, `maglevctl analyze local-only`): ") + \
        Markup("; ").join(parts)


def margin_rows(ctx: dict[str, Any]) -> list[list[str]]:
    """The margin tables as rows (controllers, candidate, smallest destabilising change), plain text."""
    got = ctx.get("margins")
    if got is None:
        return []
    rows = []
    for t in got[1]:
        rows.append([f"{t.controllers} (ρ = {t.rho_nominal:.4g} with the coin on)", "nominal", "stable" if t.rho_nominal < 1
                     else "unstable"])
        for m in t.margins:
            rows.append([t.controllers, f"{m.candidate} {m.direction}".strip(), m.text])
    return rows


def _printed_matrix(F: list[list[float]]) -> Markup:
    return Markup(" / ").join(Markup("row {}: {}".format(i + 1, escape(" ".join(f"{x:g}" for x in row))))
                              for i, row in enumerate(F))


def row_remote_gain(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    shape = item["printed"]["shape"]
    paper = Markup(f"{shape[0]} × {shape[1]}: ") + _printed_matrix(item["printed"]["F"])
    got = _design_and_spec(art, "design.h5")
    summary = art.json("design_remote.json")
    if got is None or summary is None or got[0].remote is None:
        return [_row(item, Markup('<span class="na">design.h5 / design_remote.json absent</span>'), paper,
                     Markup("&mdash;"), Markup("&mdash;"), "none")]
    design, spec = got
    fs = summary["F_shape"]
    ours = Markup(f"{num(fs[0])} × {num(fs[1])}; ‖F‖₂ = {num(summary['gain_norm'])} at θ = "
                  f"{num(art.h5('design.h5').data('remote/theta'))} 1/s")
    if list(fs.value) != list(shape):
        return [_row(item, ours, paper, Markup("shape differs"), Markup("the lifted state differs in size"),
                     f"{fs.src} (shape of design.h5 /remote/F)")]
    local_item = ctx["items"]["local_constant"]
    sign = pv.stabilising_sign(pv.sign_checks(spec, local_item["printed"]))
    if sign is None:
        return [_row(item, ours, paper, Markup("&mdash;"),
                     Markup("the printed (31) stabilises no actuator of this spec with one sign: (33) not applied"),
                     "sign check of the printed (31)")]
    chk = pv.remote_gain_check(spec, design, local_item["printed"], item["printed"], sign)
    how = ("spectral radius of A*(d) - B*(d) F with the printed (33) (reading: " + pv.MAIN_READING +
           ") on the lifted model of the rig's spec with the printed (31) on every maglev")
    per_d = Markup(", ").join(Markup(f"d = {d}: {derived(r, how)}") for d, r in chk.rho.items())
    pr = Markup(", ").join(Markup(f"d = {d}: {derived(r, 'the same with the controller-state columns set to 0')}")
                           for d, r in chk.rho_plant_refs.items())
    stable = all(r < 1 for r in chk.rho.values())
    diff = Markup(
        f"the printed gain on our lifted model (printed (31) on all three maglevs, v = {'−' if sign < 0 else '+'}G_R e, "
        f"local-only ρ(A0) = {derived(chk.rho_local, 'spectral radius of the local loop with the printed (31)')}): "
        f"ρ(A*(d) − B*(d) F) {per_d}: {'stabilising' if stable else 'not stabilising'}; best of "
        f"{chk.n_readings} readings (2 plant-state orders × 2 signs × 2 controller realisations), worst delay: "
        f"{derived(chk.rho_any_best, 'min over readings of max over delays of the spectral radius')}")
    names = ("plant", "local controller", "held reference")
    blocks = Markup("; ").join(Markup(
        f"{n} columns ‖·‖₂ printed {derived(a, 'column block 2-norm of the printed (33)')}, ours "
        f"{derived(b, 'column block 2-norm of our F, controller states in controller canonical form')}")
        for n, a, b in zip(names, chk.blocks_printed, chk.blocks_ours))
    reason = Markup(
        f"reading: the printed columns 7–9 are diagonal (one coil current per maglev), so the plant states are "
        f"listed rigid body first; {escape(pv.MAIN_READING)} puts the positions on the large columns 2, 4, 6, as our "
        f"gain has them; the printed sign convention is read so that its heave column has our gain's sign "
        f"(F = {'−' if chk.gain_sign < 0 else '+'}printed). Realisation: the printed controller states are MATLAB's, "
        f"ours are put in each controller's own controller canonical form for the comparison: ") + blocks + Markup(
        f". Only the plant and held-reference columns are realisation-independent; with the controller-state "
        f"columns set to 0 the printed gain gives ρ {pr}. The printed gain was designed on the paper's model "
        "(row “equation (14)”), whose coupling differs from ours")
    return [_row(item, ours, paper, diff, reason,
                 "lifted model of design.h5's spec (docs/method.md §4.1) with the printed (31) in controller "
                 "canonical form; design.h5 /remote/F")]


def _table_i_side(ctx: dict[str, Any], spec_rel: str, counts: dict[int, int]) -> tuple[str, Any]:
    path = (ctx["values_path"].parent / spec_rel).resolve()
    return f"plants/{path.name}", pv.delay_table_check(load_spec_file(path).spec, counts)


def row_delay_statistics(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    printed = item["printed"]
    counts = {int(k): int(v) for k, v in printed["counts"].items()}
    paper = Markup("; ").join(Markup(f"d = {d} ({d * 5} ms): {n:,} ({printed['shares'][d] * 100:g} %)")
                              for d, n in counts.items()) + Markup(f"; total {printed['samples']:,}")
    rows = []
    for key, label in (("bus_spec", "as the paper configured it"), ("whatif_spec", "what-if")):
        if key not in item:
            continue
        rel, chk = _table_i_side(ctx, item[key], counts)
        how = f"closed-form delay distribution of the Profibus model of {rel} (maglevctl.network.delays)"
        model = Markup(", ").join(Markup(f"d = {d}: {derived(q, how, scale=100.0)} %") for d, q in chk.model.items())
        ours = Markup(f"{label}: bus model of {escape(rel)} ({chk.baud / 1000:g} kbit/s, {chk.n_slaves} slave(s), bus "
                      f"cycle {derived(chk.cycle_s, 'bus cycle T_BC of the model', scale=1e3)} ms, master term "
                      f"{chk.master_cycle * 1e3:g} ± {chk.master_spread * 1e3:g} ms): ") + model
        p = float(chi2_dist.sf(chk.chi2, chk.dof)) if math.isfinite(chk.chi2) else 0.0
        diff = Markup(
            f"total variation distance ½ Σ|p − q| = {derived(chk.tv, 'half the sum of |printed share - model probability|', scale=100.0)} "
            f"points; Pearson χ² of the printed counts against the model "
            + (f"{derived(chk.chi2, 'sum (n_d - n q_d)^2 / (n q_d)')} on {chk.dof} degrees of freedom "
               f"(p = {derived(p, 'chi-square survival function')}; with 1.5 million samples even a 1-point "
               "difference is significant)" if math.isfinite(chk.chi2) else
               "infinite (the model gives some printed delays probability 0)"))
        bus_only = ", ".join(str(d) for d in chk.bus_only)
        reason = Markup(
            f"the bus cycle alone (master term 0) gives d = {escape(bus_only)} every period (total variation "
            f"{derived(chk.tv_bus_only, 'total variation distance of the bus-only delays to the printed shares', scale=100.0)} points)")
        if chk.master_cycle > 0:
            reason += Markup(
                f"; the extra term is the time from the bus cycle that delivers the inputs to the write of the outputs "
                f"(the model's master application cycle), uniform on {chk.master_cycle * 1e3:g} ± "
                f"{chk.master_spread * 1e3:g} ms in {escape(rel)}: the configuration does not fix it, its value is a "
                "calibration to Table I, so this agreement is a fit, not a prediction")
        else:
            reason += Markup(
                f"; FREEZE → UNSYNC alone costs {derived(chk.D_min, 'shortest FREEZE-to-UNSYNC time of the model', scale=1e3)} ms "
                "on this bus, longer than Table I's shortest delay (5 ms), so no non-negative extra term (the time "
                "between the bus cycle that carries y and the write of r) can reach Table I: the model's cycle "
                "structure (a whole bus cycle per Global_Control) does not describe the rig at this rate")
        rows.append(_row(item, ours, paper, diff, reason,
                         f"maglevctl.network.delays.delay_model of {rel} (closed form, no sampling); the printed counts"))
    return rows


def _period_checks(art: ArtefactDir, ctx: dict[str, Any]) -> tuple[Any, list[Any]] | None:
    """The rig's maglev 1 designed and closed at T0 = 5 and 20 ms (cached per page)."""
    if "periods" not in ctx:
        got = _design_and_spec(art, "design.h5")
        ctx["periods"] = None if got is None else _computed(
            art, "design.h5", "periods", lambda: (got[1], [pv.period_check(got[1], 0, T) for T in (0.005, 0.020)]))
    return ctx["periods"]


def row_remote_only(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    paper = Markup("on the rig: not stabilising even a single maglev at T = 20 ms; in simulation: stable")
    got = _period_checks(art, ctx)
    if got is None:
        return [_row(item, Markup('<span class="na">design.h5 absent</span>'), paper, Markup("&mdash;"),
                     Markup("&mdash;"), "none")]
    spec, (fast, slow) = got
    name = spec.actuators[0].name
    ours = Markup(f"{escape(name)} alone, the spec's weights, designed and closed at T = 20 ms: spectral radius "
                  f"{derived(slow.rho, 'closed loop of the 20-ms design with the 20-ms ZOH model')} "
                  f"({'stable' if slow.rho < 1 else 'unstable'}); at 5 ms: {derived(fast.rho, 'the same at 5 ms')}")
    diff = Markup("stable in simulation in both (the paper's simulations agree)" if slow.rho < 1 else
                  "unstable in our nominal model, where the paper's simulations were stable")
    reason = Markup(
        f"the nominal model cannot show the rig's failure; the additive-uncertainty margin 1 / max|K/(1+KG)| shrinks "
        f"from {derived(fast.additive_margin, '1 / peak of |K S| at 5 ms')} to "
        f"{derived(slow.additive_margin, '1 / peak of |K S| at 20 ms')} (row “Fig. 8”): less model error is tolerated "
        "at 20 ms (the scenario `remote-only` simulates it)")
    return [_row(item, ours, paper, diff, reason,
                 f"mixed-sensitivity design of {name} at 20 ms (maglevctl.local.hinf) and its closed loop")]


def row_sampling_sensitivity(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    paper = Markup("|K/(1+KG)| larger at 20 ms than at 5 ms; 5 ms the greatest usable period")
    got = _period_checks(art, ctx)
    if got is None:
        return [_row(item, Markup('<span class="na">design.h5 absent</span>'), paper, Markup("&mdash;"),
                     Markup("&mdash;"), "none")]
    spec, (fast, slow) = got
    parts = [Markup(f"T0 = {c.T * 1e3:g} ms: peak |K/(1+KG)| {derived(c.ks_peak, 'max over a 2000-point frequency grid of |K/(1+KG)|')} "
                    f"at {derived(c.ks_peak_hz, 'frequency of that peak')} Hz") for c in (fast, slow)]
    larger = slow.ks_peak > fast.ks_peak
    diff = Markup(f"ratio 20 ms / 5 ms {derived(slow.ks_peak / fast.ks_peak, 'peak at 20 ms / peak at 5 ms')}: "
                  + ("larger at 20 ms, as printed" if larger else "not larger at 20 ms"))
    reason = Markup("both curves are plotted below the table in the report's section “Reproduction of the "
                    "paper” (the figure “Fig. 8 on our model”)")
    return [_row(item, Markup(f"{escape(spec.actuators[0].name)}, the spec's weights, designed at each period: ")
                 + Markup("; ").join(parts), paper, diff, reason,
                 "mixed-sensitivity designs at 5 and 20 ms; |K/(1+KG)| on the unit circle")]


ROW_BUILDERS: dict[str, Callable[[ArtefactDir, dict[str, Any], dict[str, Any]], list[dict[str, Any]]]] = {
    "local_constant": row_local_constant,
    "local_integral": row_local_integral,
    "coupled_model": row_coupled_model,
    "remote_gain": row_remote_gain,
    "delay_statistics": row_delay_statistics,
    "remote_only": row_remote_only,
    "sampling_sensitivity": row_sampling_sensitivity,
    "preliminary": _experiment_rows,
    "experiment_1": _experiment_rows,
    "experiment_2": _experiment_rows,
    "experiment_3": _experiment_rows,
    "experiment_4": _experiment_rows,
}


def reproduction_rows(art: ArtefactDir, values: dict[str, Any] | None = None,
                      ctx: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """One row (or more) per printed result, in the order of the values file (``ctx``: the builders'
    shared cache, e.g. the designs at 5 and 20 ms the Fig. 8 figure reuses)."""
    values = values if values is not None else load_paper_values()
    ctx = ctx if ctx is not None else {}
    ctx.update({"values_path": values["path"], "items": values["items"]})
    rows = []
    for item_id, item in values["items"].items():
        builder = ROW_BUILDERS.get(item_id)
        if builder is None:
            raise InputFileError(f"{values['path']}: item '{item_id}' has no row builder in maglevctl.report.reproduction")
        rows.extend(builder(art, item, ctx))
    return rows


#: Plants whose builds get the reproduction section by default (the paper's rig).
PAPER_PLANTS = ("triple_maglev",)


def reproduction_section(art: ArtefactDir, include: bool | None) -> dict[str, Any] | None:
    """The report's section, or None (``include`` None: only for the paper's rig)."""
    if include is None:
        check = art.json("check.json")
        include = check is not None and check["name"].value in PAPER_PLANTS and PAPER_VALUES.is_file()
    if not include:
        return None
    values = load_paper_values()
    ctx: dict[str, Any] = {}
    rows = reproduction_rows(art, values, ctx)
    body = [[Markup(f"<strong>{escape(r['result'])}</strong><br><span class='src'>{escape(r['provenance'])}</span>"),
             r["paper"], r["ours"], r["difference"], r["reason"], Markup(f"<span class='src'>{escape(r['computation'])}</span>")]
            for r in rows]
    intro = Markup(f"<p>Every printed result of {escape(values['source'])}, beside what this build's artefacts "
                   "hold. Printed values: <code>plants/reference/paper_values.yaml</code>; numbers marked as "
                   "derived are computed from artefacts or reference files by the named computation.</p>")
    return {"id": "reproduction", "title": "Reproduction of the paper",
            "blocks": [{"kind": "text", "html": intro},
                       table(None, ["result", "paper", "ours", "difference", "reason", "computation"], body,
                             cls="repro")] + _fig8(ctx) + _margin_block(art, ctx)}


def _margin_block(art: ArtefactDir, ctx: dict[str, Any]) -> list[dict[str, Any]]:

    _margins(art, ctx)
    rows = margin_rows(ctx)
    if not rows:
        return []
    return [table(MARGINS_TITLE, ["local controllers", "candidate change (alone)", "smallest change that destabilises"],
                  [[Markup(escape(c)) for c in r] for r in rows],
                  note=Markup("Linear local-only loop with the coin's mass on the platform, nominal, the controllers "
                              "fixed; each parameter on every maglev at once, searched up to a factor of 10 either "
                              "way (maglevctl.local.margins; `maglevctl analyze local-only`)."))]


def _fig8(ctx: dict[str, Any]) -> list[dict[str, Any]]:
    """The Fig. 8 comparison as a figure (from the designs the rows made)."""
    got = ctx.get("periods")
    if got is None:
        return []
    spec, checks = got
    name = spec.actuators[0].name
    return [fig(pv.sensitivity_figure(checks, name, "fig8-sensitivity"),
                Markup(f"Fig. 8 on our model: |K/(1+KG)| of {escape(name)} with plant and controller sampled at "
                       "5 and 20 ms (each controller designed at its own period with the spec's weights)"))]


def _plain(m: Markup) -> str:
    s = re.sub(r"<br\s*/?>", " / ", str(m))
    s = re.sub(r"<[^>]+>", "", s)
    return html.unescape(s).replace("|", "\\|").replace("\n", " ").strip()


def reproduction_markdown(art: ArtefactDir, values: dict[str, Any] | None = None) -> str:
    """docs/reproduction.md: the same rows as the report's section, as a Markdown document."""
    values = values if values is not None else load_paper_values()
    ctx: dict[str, Any] = {}
    rows = reproduction_rows(art, values, ctx)
    _margins(art, ctx)
    out = [
        "<!-- generated by `maglevctl report build --reproduction docs/reproduction.md`; do not edit -->",
        "# Reproduction of the paper",
        "",
        f"Every printed result of {values['source']} that maglevctl reproduces, beside the value the rig's build "
        "(`make demo`) holds, the difference, and the reason where they differ. Each row names the computation "
        "that backs it. The printed values, with their equation or experiment number, are in "
        "`plants/reference/paper_values.yaml`; ours are read from the artefacts under `build/` (the report's "
        "\"Reproduction of the paper\" section shows the same rows, from the same code: "
        "`maglevctl.report.reproduction`). Where the printed text leaves something open (a sign convention, "
        "a state order, a realisation), the row says which reading it takes and why.",
        "",
        "| result | provenance | paper | ours | difference | reason | computation |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append("| " + " | ".join(_plain(Markup(escape(r["result"]))) if k == "result" else
                                      _plain(Markup(escape(r[k]))) if k in ("provenance", "computation") else
                                      _plain(r[k]) for k in ("result", "provenance", "paper", "ours", "difference",
                                                             "reason", "computation")) + " |")
    margins = margin_rows(ctx)
    if margins:
        out += ["", f"## {MARGINS_TITLE}", "",
                "The smallest single change of the plant that makes the linear local-only loop unstable with the "
                "coin's mass on the platform (nominal, the controllers fixed; each parameter on every maglev at once, "
                "searched up to a factor of 10 either way; `maglevctl analyze local-only`, "
                "`maglevctl.local.margins`). The rows of Experiments 1 and 2 cite it.", "",
                "| local controllers | candidate change (alone) | smallest change that destabilises |",
                "|---|---|---|"]
        out += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in margins]
    out.append("")
    return "\n".join(out)
