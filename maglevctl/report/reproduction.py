"""The paper reproduced item by item: its printed values beside ours, the difference, and why.

The paper's values live in ``plants/reference/paper_values.yaml`` (with their
equation or experiment number); ours are read from a build directory's
artefacts.  One row-builder per item id; each row names the computation
that backs its reason.  The same rows render into the report's section and
into ``docs/reproduction.md`` (:func:`reproduction_markdown`).
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from markupsafe import Markup, escape
import yaml

from maglevctl.domain.errors import InputFileError
from maglevctl.report.artefacts import ArtefactDir
from maglevctl.report.blocks import table
from maglevctl.report.fmt import derived, flag, num, poles, text
# An offset counts as removed below this fraction of the comparison's final
# error (the simulator's threshold, applied here to the final errors).
from maglevctl.simulate.scenarios import OFFSET_REMOVED_FRACTION

#: Where the paper's printed values are kept (a source checkout; a wheel has no plants/).
PAPER_VALUES = Path(__file__).resolve().parents[2] / "plants" / "reference" / "paper_values.yaml"

NOT_AVAILABLE = "printed value not available in our sources"


def load_paper_values(path: Path = PAPER_VALUES) -> dict[str, Any]:
    """The paper's printed values (``items`` by id, plus ``source``)."""
    if not path.is_file():
        raise InputFileError(f"{path}: the paper's values are not available (a source checkout has them)")
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    return {"source": data["source"], "items": {it["id"]: it for it in data["items"]}, "path": path}


def _row(item: dict[str, Any], ours: Markup, paper: Markup, diff: Markup, reason: Markup,
         computation: str) -> dict[str, Any]:
    return {"id": item["id"], "result": item["result"], "provenance": item["provenance"], "paper": paper, "ours": ours,
            "difference": diff, "reason": reason, "computation": computation}


def _na(item: dict[str, Any]) -> Markup:
    return Markup(f'<span class="na">{escape(item.get("unavailable") or NOT_AVAILABLE)}</span>')


# --------------------------------------------------------------------------- rows


def _local_rows(art: ArtefactDir, item: dict[str, Any], build: str, label: str) -> list[dict[str, Any]]:
    printed = item["printed"]
    summary = art.json(f"{build}design_local.json")
    paper = Markup(f"order {printed['order']}; coefficients: ") + _na(item)
    if summary is None:
        return [_row(item, Markup(f'<span class="na">not in this build ({escape(build)}design_local.json absent)</span>'),
                     paper, Markup("&mdash;"), Markup("&mdash;"), "none")]
    rows = []
    for a in summary["actuators"].elements():
        order = a["order"]
        ours = Markup(f"{text(a['actuator'])}: order {num(order)}, γ {num(a['gamma'])}; poles {poles(a['poles'])}")
        d = order.value - printed["order"]
        diff = Markup(f"order: ours − printed = {derived(d, 'our order minus the printed order')}; coefficients not "
                      "comparable")
        reason = Markup("orders agree" if d == 0 else "orders differ")
        if "integrator_pole" in printed:
            ps = [complex(*p) if isinstance(p, list) else complex(p) for p in a["poles"].value]
            near = min(ps, key=lambda p: abs(p - printed["integrator_pole"]))
            reason += Markup(f"; pole nearest z = 1 at distance {derived(abs(near - printed['integrator_pole']), '|p - 1| over the poles in ' + a['poles'].src)}"
                             " (the integral weight's approximate integrator)")
        rows.append(_row(item, ours, paper, diff, reason,
                         f"order and poles from {a['order'].src.rsplit('/', 1)[0]} ({label})"))
    return rows


def row_local_constant(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    return _local_rows(art, item, "", "the rig's spec, constant weights")


def row_local_integral(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    return _local_rows(art, item, "single/", "the single-maglev spec with the integral weight")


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
    hierarchical scenario stands in for a missing local-only run (same platform, load, noise)."""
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
        if removed != printed["offset_removed"] and item["scenario"] == "single":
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
    if not same_up and not printed["stays_up"] and item["scenario"] == "local-only":
        lo = art.json("design_local.json")
        if lo is not None:
            reasons.append(Markup(
                f"the consistent model's local-only loop is stable: ρ(A0) = {num(lo['local_only']['spectral_radius'])} "
                "&lt; 1 at T0 (design_local.json); the rig's coupling differs from the model (row “equation (14)”)"))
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


def row_remote_gain(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    shape = item["printed"]["shape"]
    paper = Markup(f"{shape[0]} × {shape[1]}; coefficients: ") + _na(item)
    h = art.h5("design.h5")
    summary = art.json("design_remote.json")
    if h is None or summary is None:
        return [_row(item, Markup('<span class="na">design.h5 / design_remote.json absent</span>'), paper,
                     Markup("&mdash;"), Markup("&mdash;"), "none")]
    fs = summary["F_shape"]
    ours = Markup(f"{num(fs[0])} × {num(fs[1])}; ‖F‖₂ = {num(summary['gain_norm'])} at θ = "
                  f"{num(h.data('remote/theta'))} 1/s")
    same = list(fs.value) == list(shape)
    return [_row(item, ours, paper, Markup("shape equal; coefficients not comparable" if same else "shape differs"),
                 Markup("&mdash;" if same else "the lifted state differs in size"),
                 f"{fs.src} (shape of design.h5 /remote/F)")]


def row_delay_statistics(art: ArtefactDir, item: dict[str, Any], ctx: dict[str, Any]) -> list[dict[str, Any]]:
    printed = item["printed"]["shares"]
    h = art.h5("design.h5")
    tr = _trace(art, "hierarchical")
    rows = []
    delays = probs = None
    if h is not None:
        delays, probs = h.data("remote/delays"), h.data("remote/probabilities")
    sim = None
    if tr is not None:
        th, tv = tr
        dv = th.data(f"variants/{tv}/delays")
        d_arr = np.asarray(dv.value)
        sim = (d_arr[d_arr > 0], dv.src)
    for d, p in printed.items():
        paper = Markup(f"{p * 100:g} % of {item['printed']['samples']:,} samples")
        parts = []
        if delays is not None:
            idx = [i for i, x in enumerate(delays.value.tolist()) if x == int(d)]
            if idx:
                parts.append(Markup(f"design's probability {num(probs[idx[0]], scale=100.0)} %"))
        reason = Markup("&mdash;")
        diff = Markup("&mdash;")
        comp = "spec probabilities in design.h5 /remote/probabilities"
        if sim is not None and sim[0].size:
            n = int(sim[0].size)
            share = float(np.mean(sim[0] == int(d)))
            se = math.sqrt(p * (1 - p) / n)
            parts.append(Markup(f"simulated share {derived(share, 'share of periods with this delay in ' + sim[1], scale=100.0)} % "
                                f"of {n} periods"))
            diff = Markup(f"simulated − printed {derived(share - p, 'simulated share minus printed share', scale=100.0)} points")
            reason = Markup(f"finite sample: binomial standard error √(p(1−p)/n) = "
                            f"{derived(se, 'sqrt(p (1 - p) / n) with the printed p', scale=100.0)} points; the difference is "
                            f"{derived(abs(share - p) / se if se else 0.0, '|difference| / standard error')} standard errors")
            comp += f"; delays of {sim[1]} (seeded draw from those probabilities)"
        rows.append(_row({**item, "result": f"{item['result']}: d = {d} ({int(d) * 5} ms at T0 = 5 ms)"},
                         Markup("; ").join(parts) if parts else Markup("&mdash;"), paper, diff, reason, comp))
    return rows


ROW_BUILDERS: dict[str, Callable[[ArtefactDir, dict[str, Any], dict[str, Any]], list[dict[str, Any]]]] = {
    "local_constant": row_local_constant,
    "local_integral": row_local_integral,
    "coupled_model": row_coupled_model,
    "experiment_1": _experiment_rows,
    "experiment_2": _experiment_rows,
    "experiment_3": _experiment_rows,
    "experiment_4": _experiment_rows,
    "experiment_4_integral": _experiment_rows,
    "remote_gain": row_remote_gain,
    "delay_statistics": row_delay_statistics,
}


def reproduction_rows(art: ArtefactDir, values: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """One row (or more) per printed result, in the order of the values file."""
    values = values if values is not None else load_paper_values()
    ctx = {"values_path": values["path"]}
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
    rows = reproduction_rows(art, values)
    body = [[Markup(f"<strong>{escape(r['result'])}</strong><br><span class='src'>{escape(r['provenance'])}</span>"),
             r["paper"], r["ours"], r["difference"], r["reason"], Markup(f"<span class='src'>{escape(r['computation'])}</span>")]
            for r in rows]
    intro = Markup(f"<p>Every printed result of {escape(values['source'])}, beside what this build's artefacts "
                   "hold. Printed values: <code>plants/reference/paper_values.yaml</code>; numbers marked as "
                   "derived are computed from artefacts or reference files by the named computation.</p>")
    return {"id": "reproduction", "title": "Reproduction of the paper",
            "blocks": [{"kind": "text", "html": intro},
                       table(None, ["result", "paper", "ours", "difference", "reason", "computation"], body,
                             cls="repro")]}


def _plain(m: Markup) -> str:
    s = re.sub(r"<br\s*/?>", " / ", str(m))
    s = re.sub(r"<[^>]+>", "", s)
    return html.unescape(s).replace("|", "\\|").replace("\n", " ").strip()


def reproduction_markdown(art: ArtefactDir, values: dict[str, Any] | None = None) -> str:
    """docs/reproduction.md: the same rows as the report's section, as a Markdown document."""
    values = values if values is not None else load_paper_values()
    rows = reproduction_rows(art, values)
    out = [
        "<!-- generated by `maglevctl report build --reproduction docs/reproduction.md`; do not edit -->",
        "# Reproduction of the paper",
        "",
        f"Every printed result of {values['source']} that maglevctl reproduces, beside the value the rig's build "
        "(`make demo`) holds, the difference, and the reason where they differ. Each row names the computation "
        "that backs it. The printed values, with their equation or experiment number, are in "
        "`plants/reference/paper_values.yaml`; ours are read from the artefacts under `build/` (the report's "
        "\"Reproduction of the paper\" section shows the same rows, from the same code: "
        "`maglevctl.report.reproduction`). A printed value our sources do not state is marked "
        f"\"{NOT_AVAILABLE}\" rather than guessed.",
        "",
        "| result | provenance | paper | ours | difference | reason | computation |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append("| " + " | ".join(_plain(Markup(escape(r["result"]))) if k == "result" else
                                      _plain(Markup(escape(r[k]))) if k in ("provenance", "computation") else
                                      _plain(r[k]) for k in ("result", "provenance", "paper", "ours", "difference",
                                                             "reason", "computation")) + " |")
    out.append("")
    return "\n".join(out)
