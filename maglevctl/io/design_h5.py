"""design.h5: reading and writing the design artefact (its layout below).

Layout::

    /                  attrs: format_version, maglevctl_version, plant_name, plant_sha256
    /plant/spec_yaml   the exact plant spec text the design came from
    /plant/spec_resolved_json   the validated spec, explicit-model CSV files resolved
    /local             attrs: actuators (order), T0
    /local/<actuator>/{A,B,C,D}   attrs: gamma, gamma_opt, gamma_achieved, T0, backoff, method, weights (JSON)
    /local/closed_loop/{A0,B0,C0}   chi+ = A0 chi + B0 r, y = C0 chi
    /remote/{F, X, theta, N, delays, probabilities, C_star, A_star/<d>, B_star/<d>}
            (+ gamma, alpha, E_w, C_z, D_zw, r_max, v_max, scenarios for a deployable design,
             attrs w_names, z_names, scenario_names, robust_rounds; docs/remote-design.md)
            (+ A_aug/<d>, B_aug/<d> with integral action, and C_int when the
             integrators accumulate combinations of the outputs, s+ = s - C_int y)  attrs: theta_max, backoff, lam, T0, integral, solver, ...
            buffered policy: A_late, B_late (the dropout mode), attrs policy, late_probability;
            attrs objective (mean-square) and certificate (delay-dependent, with X_delay/<d>)
            only when not the defaults (docs/policies.md)
    /kalman/{V, W, C, L/<d>, P/<d>}

The file is always written whole, to a temporary file renamed into place,
with no timestamps and a fixed order, so it is byte-for-byte reproducible.
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import h5py

from maglevctl._version import __version__
from maglevctl.io.atomic import atomic_path
from maglevctl.domain.design import Design, KalmanGains, LocalController, RemoteController
from maglevctl.domain.errors import InputFileError
from maglevctl.io.hdf5 import probe, reading
from maglevctl.io.inputs import require_input_file
from maglevctl.io.output import written_by_maglevctl

FORMAT_VERSION = 1


def write_design(path: str | Path, design: Design) -> None:
    """Write ``design`` to ``path`` atomically (whole file, deterministic bytes)."""
    with atomic_path(path, suffix=".h5") as tmp:
        with h5py.File(tmp, "w", libver=("earliest", "v110"), track_order=True) as f:
            _write_file(f, design)


def _write_file(f: Any, design: Design) -> None:
    f.attrs["format_version"] = FORMAT_VERSION
    f.attrs["maglevctl_version"] = __version__
    f.attrs["plant_name"] = design.plant_name
    f.attrs["plant_sha256"] = design.plant_sha256
    plant = f.create_group("plant")
    plant.create_dataset("spec_yaml", data=design.plant_text)
    plant.create_dataset("spec_resolved_json", data=design.plant_json)
    _write_local(f.create_group("local"), design)
    if design.remote is not None:
        _write_remote(f.create_group("remote"), design.remote)
    if design.kalman is not None:
        _write_kalman(f.create_group("kalman"), design.kalman)


def _write_local(g: Any, design: Design) -> None:
    g.attrs["actuators"] = json.dumps([c.name for c in design.local])
    if design.local:
        g.attrs["T0"] = design.local[0].T0
    for c in design.local:
        sub = g.create_group(c.name)
        for key in ("A", "B", "C", "D"):
            sub.create_dataset(key, data=np.asarray(getattr(c, key), dtype=float))
        for key in ("gamma", "gamma_opt", "gamma_achieved", "T0", "backoff"):
            sub.attrs[key] = float(getattr(c, key))
        sub.attrs["method"] = c.method
        sub.attrs["weights"] = json.dumps(c.weights, sort_keys=True)
    if design.local_closed_loop is not None:
        cl = g.create_group("closed_loop")
        for key in ("A0", "B0", "C0"):
            cl.create_dataset(key, data=design.local_closed_loop[key])


def _write_by_delay(g: Any, name: str, mats: dict[int, np.ndarray]) -> None:
    sub = g.create_group(name)
    for d in sorted(mats):
        sub.create_dataset(str(d), data=np.asarray(mats[d], dtype=float))


def _write_remote(g: Any, r: RemoteController) -> None:
    g.create_dataset("F", data=r.F)
    g.create_dataset("X", data=r.X)
    g.create_dataset("theta", data=float(r.theta))
    g.create_dataset("N", data=int(r.N))
    g.create_dataset("delays", data=np.array(r.delays, dtype=np.int64))
    g.create_dataset("probabilities", data=np.array(r.probabilities, dtype=float))
    g.create_dataset("C_star", data=r.C_star)
    _write_by_delay(g, "A_star", r.A_star)
    _write_by_delay(g, "B_star", r.B_star)
    if r.integral and r.C_int is not None:
        g.create_dataset("C_int", data=r.C_int)
    if r.integral:
        _write_by_delay(g, "A_aug", r.A_aug)
        _write_by_delay(g, "B_aug", r.B_aug)
    for key in ("theta_max", "backoff", "lam", "T0", "theta_open_loop", "theta_certified"):
        g.attrs[key] = float(getattr(r, key))
    g.attrs["integral"] = bool(r.integral)
    g.attrs["solver"] = r.solver
    g.attrs["n_solves"] = int(r.n_solves)
    g.attrs["theta_per_delay"] = json.dumps({str(k): v for k, v in sorted(r.theta_per_delay.items())})
    if r.gamma is not None:
        # the deployable design's certificates (docs/remote-design.md)
        g.create_dataset("gamma", data=float(r.gamma))
        for key in ("E_w", "C_z", "D_zw", "r_max", "v_max", "scenarios"):
            g.create_dataset(key, data=np.asarray(getattr(r, key), dtype=float))
        g.create_dataset("alpha", data=float(r.alpha))
        g.attrs["w_names"] = json.dumps(list(r.w_names))
        g.attrs["z_names"] = json.dumps(list(r.z_names))
        g.attrs["scenario_names"] = json.dumps(list(r.scenario_names))
        g.attrs["robust_rounds"] = int(r.robust_rounds)
    _write_policy(g, r)


def _write_policy(g: Any, r: RemoteController) -> None:
    """Delay policy, objective and certificate (remote/policies.py): written only when not the defaults,
    so a gridded worst-case common-X design has the bytes it had before they existed."""
    if r.policy != "gridded":
        g.attrs["policy"] = r.policy
        g.attrs["late_probability"] = float(r.late_probability)
        if r.A_late is not None and r.B_late is not None:
            g.create_dataset("A_late", data=np.asarray(r.A_late, dtype=float))
            g.create_dataset("B_late", data=np.asarray(r.B_late, dtype=float))
    if r.objective != "worst-case":
        g.attrs["objective"] = r.objective
    if r.certificate != "common":
        g.attrs["certificate"] = r.certificate
        _write_by_delay(g, "X_delay", r.X_delay)


def _write_kalman(g: Any, k: KalmanGains) -> None:
    for key in ("V", "W", "C"):
        g.create_dataset(key, data=getattr(k, key))
    _write_by_delay(g, "L", k.L)
    _write_by_delay(g, "P", k.P)


def read_design(path: str | Path) -> Design:
    """Read a design.h5; :class:`InputFileError` if it is missing or not a maglevctl design."""
    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: no such design file")

    require_input_file(path, "design file")
    with open(path, "rb") as head:
        if head.read(len(_HDF5_SIGNATURE)) != _HDF5_SIGNATURE:
            raise InputFileError(f"{path}: not an HDF5 file (not a design file)")
    probe(path, "design file")
    with reading(path, "design file"):
        return _read_design(path)


#: The first bytes of every HDF5 file (a file without them is not HDF5 at all, rather than corrupt).
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _read_design(path: Path) -> Design:
    with h5py.File(path, "r") as f:
        if "format_version" not in f.attrs or "plant" not in f:
            raise InputFileError(f"{path}: not a maglevctl design file (no format_version)")
        if int(f.attrs["format_version"]) != FORMAT_VERSION:
            raise InputFileError(f"{path}: design format {int(f.attrs['format_version'])}, expected {FORMAT_VERSION}")
        try:
            local = _read_local(f["local"]) if "local" in f else ()
            closed = None
            if "local" in f and "closed_loop" in f["local"]:
                closed = {k: _arr(f["local/closed_loop"], k) for k in ("A0", "B0", "C0")}
            remote = _read_remote(f["remote"]) if "remote" in f else None
            kalman = _read_kalman(f["kalman"]) if "kalman" in f else None
            return Design(
                plant_name=str(f.attrs["plant_name"]),
                plant_sha256=str(f.attrs["plant_sha256"]),
                plant_text=f["plant/spec_yaml"][()].decode("utf-8"),
                plant_json=f["plant/spec_resolved_json"][()].decode("utf-8"),
                local=local,
                remote=remote,
                kalman=kalman,
                local_closed_loop=closed,
            )
        except KeyError as exc:
            if "doesn't exist" not in str(exc):
                raise  # a damaged object header, not a missing one: corrupt (see read_design)
            raise InputFileError(f"{path}: incomplete design file ({exc.args[0]})") from None


def _arr(g: Any, key: str) -> Any:
    """Dataset ``key`` of group ``g``: numbers only, and finite; ValueError naming it otherwise (corrupt file)."""
    ds = g[key]
    if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in "iufb":
        raise ValueError(f"{g.name.rstrip('/')}/{key} is not a numeric dataset")
    value = ds[()]
    if ds.dtype.kind == "f" and not np.all(np.isfinite(value)):
        raise ValueError(f"{g.name.rstrip('/')}/{key} holds NaN or infinity")
    return value


#: The shape of each local controller matrix for a controller of order k (SISO).
_LOCAL_SHAPES = {"A": ("k", "k"), "B": ("k", 1), "C": (1, "k"), "D": (1, 1)}


def _check_local_shapes(name: str, mats: dict[str, Any]) -> None:
    k = np.shape(mats["A"])[0] if np.ndim(mats["A"]) == 2 else -1
    for key, shape in _LOCAL_SHAPES.items():
        want = tuple(k if d == "k" else d for d in shape)
        if np.shape(mats[key]) != want:
            raise ValueError(f"/local/{name}/{key} has shape {np.shape(mats[key])}, expected {want}")


def _read_local(g: Any) -> tuple[LocalController, ...]:
    out = []
    for name in json.loads(g.attrs["actuators"]):
        sub = g[name]
        a = sub.attrs
        mats = {key: _arr(sub, key) for key in _LOCAL_SHAPES}
        _check_local_shapes(name, mats)
        out.append(LocalController(
            name=name, **mats,
            T0=float(a["T0"]), gamma_opt=float(a["gamma_opt"]), gamma=float(a["gamma"]),
            gamma_achieved=float(a["gamma_achieved"]), backoff=float(a["backoff"]), method=str(a["method"]),
            weights=json.loads(a["weights"]),
        ))
    return tuple(out)


def _read_by_delay(g: Any) -> dict[int, np.ndarray]:
    return {int(k): _arr(g, k) for k in sorted(g.keys(), key=int)}


def _read_remote(g: Any) -> RemoteController:
    a = g.attrs
    integral = bool(a["integral"])
    return RemoteController(
        F=_arr(g, "F"), X=_arr(g, "X"), theta=float(_arr(g, "theta")), theta_max=float(a["theta_max"]),
        backoff=float(a["backoff"]), lam=float(a["lam"]), N=int(_arr(g, "N")),
        T0=float(a["T0"]), delays=tuple(int(d) for d in _arr(g, "delays")),
        probabilities=tuple(float(p) for p in _arr(g, "probabilities")),
        A_star=_read_by_delay(g["A_star"]), B_star=_read_by_delay(g["B_star"]), C_star=_arr(g, "C_star"),
        integral=integral,
        A_aug=_read_by_delay(g["A_aug"]) if integral else {},
        B_aug=_read_by_delay(g["B_aug"]) if integral else {},
        C_int=_arr(g, "C_int") if integral and "C_int" in g else None,
        solver=str(a["solver"]), n_solves=int(a["n_solves"]), solve_time_s=0.0,
        theta_certified=float(a["theta_certified"]),
        theta_open_loop=float(a["theta_open_loop"]),
        theta_per_delay={int(k): float(v) for k, v in json.loads(a["theta_per_delay"]).items()},
        **_read_deployable(g),
        policy=str(a.get("policy", "gridded")),
        late_probability=float(a.get("late_probability", 0.0)),
        objective=str(a.get("objective", "worst-case")),
        certificate=str(a.get("certificate", "common")),
        X_delay=_read_by_delay(g["X_delay"]) if "X_delay" in g else {},
        A_late=_arr(g, "A_late") if "A_late" in g else None,
        B_late=_arr(g, "B_late") if "B_late" in g else None,
    )


def _read_deployable(g: Any) -> dict[str, Any]:
    """The deployable design's fields, empty for designs made before them (the defaults apply)."""
    if "gamma" not in g:
        return {}
    a = g.attrs
    out: dict[str, Any] = {key: _arr(g, key) for key in ("E_w", "C_z", "D_zw", "r_max", "v_max", "scenarios")}
    out.update(gamma=float(_arr(g, "gamma")), alpha=float(_arr(g, "alpha")),
               w_names=tuple(json.loads(a["w_names"])), z_names=tuple(json.loads(a["z_names"])),
               scenario_names=tuple(json.loads(a["scenario_names"])), robust_rounds=int(a["robust_rounds"]))
    return out


def _read_kalman(g: Any) -> KalmanGains:
    return KalmanGains(V=_arr(g, "V"), W=_arr(g, "W"), C=_arr(g, "C"), L=_read_by_delay(g["L"]), P=_read_by_delay(g["P"]))


def design_arrays_sha256(path: str | Path) -> str:
    """sha256 over every dataset of a design file: its path, dtype, shape and bytes, in sorted order.

    Independent of HDF5's on-disk layout, so a certificate names the numbers
    it certified, not the container.
    """
    return design_array_digests(path)[0]


def design_array_sha256s(path: str | Path) -> dict[str, str]:
    """Per-dataset sha256 of a design file (dataset path -> hex; path, dtype, shape and bytes hashed)."""
    return design_array_digests(path)[1]


def design_array_digests(path: str | Path) -> tuple[str, dict[str, str]]:
    """The whole-design digest of :func:`design_arrays_sha256` and the per-dataset digests, in one read."""
    with reading(path, "design file"), h5py.File(path, "r") as f:
        return _digests(f)


def design_digests(design: Design) -> tuple[str, dict[str, str]]:
    """:func:`design_array_digests` of the file :func:`write_design` would write for ``design``.

    The design is written into an HDF5 file held in memory (the same writer,
    the same datasets read back), so the digests are those of the file on
    disk without writing one.
    """
    with h5py.File(io.BytesIO(), "w", libver=("earliest", "v110"), track_order=True) as f:
        _write_file(f, design)
        return _digests(f)


def _digests(f: Any) -> tuple[str, dict[str, str]]:
    digest = hashlib.sha256()
    each: dict[str, str] = {}
    names: list[str] = []
    f.visit(lambda n: names.append(n) if isinstance(f[n], h5py.Dataset) else None)
    for name in sorted(names):
        data = f[name][()]
        arr = np.asarray(data if not isinstance(data, bytes) else np.frombuffer(data, dtype=np.uint8))
        arr = np.ascontiguousarray(arr)
        head = f"{name}|{arr.dtype.str}|{arr.shape}|".encode()
        digest.update(head)
        digest.update(arr.tobytes())
        one = hashlib.sha256(head)
        one.update(arr.tobytes())
        each[name] = one.hexdigest()
    return digest.hexdigest(), each


def is_maglevctl_artefact(path: str | Path) -> bool:
    """True if ``path`` is an HDF5 file maglevctl wrote (safe to replace); see :mod:`maglevctl.io.output`."""
    return written_by_maglevctl(path)
