"""The only place plant spec files are read (docs/method.md §9, "Layers").

:func:`load_spec_file` returns a validated :class:`~maglevctl.domain.spec.load.LoadedSpec`
or raises :class:`~maglevctl.domain.errors.SpecError` with one line naming the field
path (``actuators[1].R: must be > 0``), the YAML line that is malformed, or the model
that cannot be built.  The YAML and the schema are the domain layer's
(:mod:`maglevctl.domain.spec.load`); here the file is read, an explicit model's CSV
files are resolved, and the linear models and the bus model every stage builds are
checked to exist, so that a spec is refused on loading instead of inside a stage.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from maglevctl.domain.design import Design
from maglevctl.domain.errors import InputFileError, SpecError
from maglevctl.domain.limits import SPEC_KB, check_file_size
from maglevctl.domain.spec.load import LoadedSpec, read_spec_mapping, sha256_text, validate_schema
from maglevctl.domain.spec.model import PlantSpec
from maglevctl.io.inputs import input_problem
from maglevctl.network.grid import design_grid
from maglevctl.plant.model import local_design_mass, platform_matrices, single_maglev_matrices

__all__ = ["load_spec", "load_spec_file", "parse_spec", "validate_spec", "spec_of_design"]


def load_spec(path: str | Path) -> PlantSpec:
    """Load and validate a plant spec file.  See :func:`load_spec_file`."""
    return load_spec_file(path).spec


def load_spec_file(path: str | Path) -> LoadedSpec:
    """Load, validate and hash a plant spec YAML file.

    Raises
    ------
    SpecError
        Missing file, malformed YAML (with its line), or invalid content.
    """
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise SpecError(f"{path}: no such file")
    problem = input_problem(path, "plant spec")
    if problem is not None:  # a folder, a FIFO, /dev/zero: never opened (reading some never ends)
        raise SpecError(problem)
    check_file_size(path, SPEC_KB, "plant spec")
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise SpecError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise SpecError(f"{path}: is a directory, not a plant spec") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    spec = parse_spec(text, base_dir=path.parent, source=str(path))
    return LoadedSpec(spec=spec, path=path, text=text, sha256=sha256_text(text))


def parse_spec(text: str, base_dir: Path | None = None, source: str = "<spec>") -> PlantSpec:
    """Validate a spec given as YAML text (``base_dir`` resolves CSV model files)."""
    return validate_spec(read_spec_mapping(text, source), base_dir=base_dir)

def validate_spec(data: dict[str, Any], base_dir: Path | None = None) -> PlantSpec:
    """Validate a spec mapping; raise :class:`SpecError` naming the first bad field."""
    spec = validate_schema(data)
    if spec.platform.linear_model is not None:
        spec = _resolve_linear_model(spec, base_dir)
    _check_bus_model(spec)
    _check_model_range(spec)
    return spec


#: e^x overflows a double above x = 709.78: a mode whose lam T0 exceeds this
#: has no ZOH discretisation e^{A T0} in floating point (a margin below it).
_MAX_EXPONENT = 700.0


def _check_model_range(spec: PlantSpec) -> None:
    """The linear models every stage builds must be finite, and discretisable at T0.

    Each value may be valid alone (``platform.mass: 1e-308``, ``sampling.T0:
    1e300``) and still overflow the models built from them; refused here,
    naming the model, instead of a linear-algebra error inside a design stage.
    """
    T0 = spec.sampling.T0

    def discretisable(A: Any, where: str) -> None:
        lam = np.linalg.eigvals(A)
        if not np.all(np.isfinite(lam)):
            raise SpecError("its linear model has non-finite poles (the values are beyond double precision's "
                            "range together)", path=where)
        growth = float(np.max(lam.real)) * T0
        if growth > _MAX_EXPONENT:
            raise SpecError(f"its open-loop model grows by e^{growth:.3g} over one sampling period T0 = {T0:g} s, "
                            "beyond double precision: no discrete model exists", path=where)

    with np.errstate(all="ignore"):
        mass = local_design_mass(spec)
        for i, a in enumerate(spec.actuators):
            mats = single_maglev_matrices(a.R, a.L, a.K1, a.K2, a.K3, a.Q, mass)
            if not all(np.all(np.isfinite(M)) for M in mats):
                raise SpecError("its single-maglev model overflows double precision (R, L, K1, K2, K3, Q and the "
                                "design mass are out of range together)", path=f"actuators[{i}]")
            discretisable(mats[0], f"actuators[{i}]")
        m = platform_matrices(spec)
        if not all(np.all(np.isfinite(M)) for M in (m.A, m.B, m.C)):
            raise SpecError("its linear model overflows double precision (the mass, inertia, positions and "
                            "actuator values are out of range together)", path="platform")
        discretisable(m.A, "platform")


#: A master cycle (plus spread) above this many remote periods N T0 cannot
#: give delays within 1..N-1 (the delay from FREEZE includes the whole
#: master cycle); the closed-form model would count bus cycles up to it.
_CYCLE_PERIODS_BEYOND = 1.0


def _check_bus_model(spec: PlantSpec) -> None:
    """A spec without measured delays designs with its Profibus model's delays: they must fit 1..N-1.

    The same check as the design stages (maglevctl.network.grid.design_grid),
    made on loading so that ``check`` refuses such a spec too.
    """
    net = spec.network
    if net.delays is not None or net.profibus is None:
        return
    master = net.profibus.master
    period = spec.sampling.N * spec.sampling.T0
    if master.cycle + master.spread > (1.0 + _CYCLE_PERIODS_BEYOND) * period:
        raise SpecError(f"{master.cycle + master.spread:g} s (cycle + spread) exceeds the remote period N T0 = "
                        f"{period:g} s: every delay would lie beyond 1..N-1", path="network.profibus.master.cycle")
    design_grid(spec)


def _resolve_linear_model(spec: PlantSpec, base_dir: Path | None) -> PlantSpec:
    """Replace CSV file names of an explicit model by their matrices, checking shapes."""
    lm = spec.platform.linear_model
    assert lm is not None
    n = spec.n_actuators
    nx = n + 6 if spec.platform.kind == "rigid" else 3
    expected = {"A": (nx, nx), "B": (nx, n), "C": (n, nx)}
    resolved: dict[str, list[list[float]]] = {}
    for key, shape in expected.items():
        field = f"platform.linear_model.{key}"
        value = getattr(lm, key)
        if isinstance(value, str):
            csv = (base_dir or Path(".")) / value
            if not csv.exists() and not csv.is_symlink():
                raise SpecError(f"file {csv} not found", path=field)
            problem = input_problem(csv, "comma-separated matrix file")
            if problem is not None:
                raise SpecError(problem, path=field)
            # A model's CSV is part of the spec: the spec's size limit bounds it too.
            check_file_size(csv, SPEC_KB, "explicit model file")
            try:
                matrix = np.loadtxt(csv, delimiter=",", ndmin=2)
            except FileNotFoundError:
                raise SpecError(f"file {csv} not found", path=field) from None
            except ValueError as exc:
                raise SpecError(f"cannot read {csv} as comma-separated numbers ({exc})", path=field) from None
        else:
            rows = {len(r) for r in value}
            if len(rows) > 1:
                raise SpecError("rows have different lengths", path=field)
            if not value or not value[0]:
                raise SpecError(f"empty matrix, expected {shape[0]}x{shape[1]}", path=field)
            matrix = np.array(value, dtype=float).reshape(len(value), -1)
        if matrix.shape != shape:
            raise SpecError(f"shape {matrix.shape[0]}x{matrix.shape[1]}, expected {shape[0]}x{shape[1]}", path=field)
        if not np.all(np.isfinite(matrix)):
            raise SpecError("must be finite (NaN or infinity found)", path=field)
        resolved[key] = matrix.tolist()
    new_lm = lm.model_copy(update=resolved)
    platform = spec.platform.model_copy(update={"linear_model": new_lm})
    return spec.model_copy(update={"platform": platform})


def spec_of_design(design: Design, plant: LoadedSpec | None = None) -> PlantSpec:
    """The plant spec a design came from: the embedded copy, or ``plant`` if its hash matches."""
    if plant is not None:
        if plant.sha256 != design.plant_sha256:
            raise InputFileError(
                f"{plant.path}: plant spec sha256 {plant.sha256[:12]}... does not match the one the design was "
                f"made from ({design.plant_sha256[:12]}...); re-run design-local with this spec"
            )
        return plant.spec
    if sha256_text(design.plant_text) != design.plant_sha256:
        raise InputFileError("design file's embedded plant spec does not match its recorded sha256")

    return validate_spec(json.loads(design.plant_json))


