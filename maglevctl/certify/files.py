"""Re-verify design files in place, writing nothing: what the pre-commit hook runs (``maglevctl reverify``).

Each path that is a maglevctl design file (an HDF5 file with maglevctl's
root attributes and a ``/plant`` group, :func:`maglevctl.io.output.artefact_kind`)
is checked by the verify stage itself (:func:`maglevctl.certify.stage.verify_design`,
the design's own gate: verify's default unless its policy or objective says
otherwise) against its plant spec: the one given, or else the spec file
among the candidates whose sha256 is the one the design records.  Other
paths (traces, foreign HDF5 files, anything else a hook's file pattern let
through) are skipped.  No certificate is written: a hook must not change
the working tree.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from maglevctl.certify.stage import DEFAULT_REQUIRED, verify_design
from maglevctl.io.specs import load_spec_file
from maglevctl.io.design_h5 import design_array_digests, read_design
from maglevctl.io.output import DESIGN, artefact_kind


@dataclass(frozen=True)
class FileVerdict:
    """One path's outcome: ``status`` is ``"passed"``, ``"failed"`` or ``"skipped"``."""

    path: Path
    status: str
    spec: Path | None = None
    failed: list[str] = field(default_factory=list)
    reason: str = ""


def spec_by_sha256(sha256: str, candidates: Iterable[Path]) -> Path | None:
    """The first candidate file (in sorted order) whose bytes hash to ``sha256``, or None."""
    for path in sorted(Path(p) for p in candidates):
        try:
            if path.is_file() and hashlib.sha256(path.read_bytes()).hexdigest() == sha256:
                return path
        except OSError:
            continue
    return None


def reverify_files(paths: Iterable[Path], plant: Path | None = None,
                   candidates: Iterable[Path] = ()) -> list[FileVerdict]:
    """Re-verify every design among ``paths`` (module docstring).

    Parameters
    ----------
    paths : iterable of Path
        Files to look at (a hook's changed files).
    plant : Path or None
        The spec every design is checked against; None: looked up by sha256 among ``candidates``.
    candidates : iterable of Path
        Spec files to look the design's spec up in (a repository's tracked YAML files).
    """
    candidates = list(candidates)
    loaded_given = load_spec_file(plant) if plant is not None else None
    out = []
    for path in paths:
        path = Path(path)
        if artefact_kind(path) != DESIGN:
            out.append(FileVerdict(path, "skipped", reason="not a maglevctl design file"))
            continue
        design = read_design(path)
        if loaded_given is not None:
            loaded = loaded_given
        else:
            spec = spec_by_sha256(design.plant_sha256, candidates)
            if spec is None:
                out.append(FileVerdict(path, "failed", failed=["plant spec"], reason=(
                    f"no plant spec among the {len(candidates)} candidate(s) has the sha256 this design records "
                    f"({design.plant_sha256[:12]}...): the spec changed after the design, or is not committed "
                    "(rerun the design, or name the spec with --plant)")))
                continue
            loaded = load_spec_file(spec)
        total, _ = design_array_digests(path)
        if design.remote is None or design.kalman is None:
            out.append(FileVerdict(path, "failed", loaded.path, ["remote"],
                                   "the design has no remote level (design-remote) to verify"))
            continue
        result = verify_design(design, total, loaded, DEFAULT_REQUIRED)
        out.append(FileVerdict(path, "passed" if result.passed else "failed", loaded.path, list(result.failed),
                               "" if result.passed else f"failed checks: {', '.join(result.failed)}"))
    return out
