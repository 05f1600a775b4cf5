"""verify's named tolerances and gates (a leaf of :mod:`maglevctl.certify`: it imports nothing from it).

The verdict's default gate, the state-feedback gate of schema-1 designs, and
the tolerance by which stored and rebuilt matrices must agree; read by the
stage (:mod:`maglevctl.certify.stage`), by the checks of the deployed design
and of the delay policies, and by the codegen gate.
"""

from __future__ import annotations

import numpy as np

from maglevctl.domain.design import Array

__all__ = ["MODEL_MATCH_RTOL", "MODEL_MATCH_FLOOR", "JSR_MAX_LENGTH", "DEFAULT_REQUIRED",
           "ROBUSTNESS_CHECKS", "STATE_FEEDBACK_REQUIRED", "rel_diff"]

#: Stored and recomputed model matrices must agree entry by entry to this
#: relative tolerance.  The two come from different computations (design-remote's
#: lifting formulas, verify's fast-rate simulation), each within a few hundred
#: eps of the exact matrix, so anything above 1e-9 means the file or the spec
#: changed.
MODEL_MATCH_RTOL = 1e-9

#: Entries below this fraction of a matrix's largest entry are compared
#: against that floor instead of their own magnitude: such entries come out of
#: cancellations (sums of terms near the largest ones), whose rounding is of
#: order eps times the largest entry, not eps times their own size (measured:
#: 3e-16 of the largest entry on a 4-maglev rig, 1e-3 relative to the entry
#: itself).  At 1e-4 the absolute tolerance there is 1e-13 of the largest
#: entry, 300 times the rounding.
MODEL_MATCH_FLOOR = 1e-4

#: Longest switching products enumerated for the JSR lower bound.
JSR_MAX_LENGTH = 6

#: Checks that gate the verdict unless --require says otherwise.  What each
#: proves (docs/verify.md has the table): model_match, spectral_radius,
#: lyapunov_exact and mean_square the nominal state-feedback loop
#: (lyapunov_exact in exact arithmetic); attenuation and amplitude exact
#: certificates of the nominal state-feedback loop; observer the nominal
#: output-feedback loop (runtime predictor, switching delays: stability only);
#: robust_sampled a *sample* of the uncertainty set (seeded draws and
#: one-at-a-time face points), state feedback, in floating point; fallback
#: the switched system of hierarchical operation, hold and local-only (nominal,
#: state feedback).  The proven robustness bracket ``robust`` (output feedback
#: over the whole box, certify/robust_proof.py) is computed and reported on
#: every design but not gated by default: the paper rig's designs reach
#: k_proven far below ROBUST_REQUIRED_K (docs/verify.md), so requiring it would
#: refuse every design.
DEFAULT_REQUIRED = ("model_match", "spectral_radius", "lyapunov_exact", "mean_square",
                    "robust_sampled", "attenuation", "amplitude", "observer", "fallback")

#: Checks that claim robustness over the spec's uncertainty: vacuous when no parameter moves.
ROBUSTNESS_CHECKS = ("robust", "robust_sampled")

#: The schema-1 gate: the state-feedback certificate alone (for designs made before schema 2).
STATE_FEEDBACK_REQUIRED = ("model_match", "spectral_radius", "lyapunov_exact", "mean_square")


def rel_diff(a: Array, b: Array) -> float:
    """Largest entrywise difference relative to each recomputed entry (floored, see MODEL_MATCH_FLOOR)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return float("inf")
    if b.size == 0:
        return 0.0
    floor = MODEL_MATCH_FLOOR * max(float(np.max(np.abs(b))), 1e-300)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), floor)))
