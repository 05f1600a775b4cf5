"""Reading open-circuit identification logs (HDF5 or CSV; see ``docs/identify.md``).

A log holds three equally long columns: ``time`` [s], ``position`` (sensor
volts ``"V"`` or metres ``"m"``) and ``voltage`` [V].  Every problem is raised
as :class:`~maglevctl.domain.errors.InputFileError` with a one-line message naming
the file and the problem.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import h5py

from maglevctl.domain.errors import InputFileError
from maglevctl.domain.limits import LOG_MB, check_file_size
from maglevctl.io.hdf5 import cause, probe, reading
from maglevctl.io.inputs import input_problem

PositionUnits = Literal["V", "m"]
#: Position units a log may declare.
POSITION_UNITS: tuple[str, ...] = ("V", "m")
COLUMNS = ("time", "position", "voltage")
#: File name suffixes read as HDF5; everything else must be CSV.
HDF5_SUFFIXES = (".h5", ".hdf5", ".hdf")
CSV_SUFFIXES = (".csv",)


@dataclass(frozen=True)
class QLogData:
    """An identification log as read from a file.

    Attributes
    ----------
    path : pathlib.Path
        The file read.
    time : numpy.ndarray
        Sample times [s], strictly increasing.
    position : numpy.ndarray
        Position, in ``position_units``.
    position_units : {"V", "m"}
        ``"V"``: sensor volts (divide by K3 for metres); ``"m"``: metres.
    voltage : numpy.ndarray
        Open-circuit coil voltage [V].
    """

    path: Path
    time: np.ndarray
    position: np.ndarray
    position_units: PositionUnits
    voltage: np.ndarray

    def position_m(self, K3: float) -> np.ndarray:
        """Position in metres, converting sensor volts with ``z = y / K3`` [V/m]."""
        return self.position / K3 if self.position_units == "V" else self.position


def _fail(path: Path, problem: str) -> InputFileError:
    return InputFileError(f"{path}: {problem}")


def _units(path: Path, declared: str | None, option: str | None) -> PositionUnits:
    """Reconcile units declared in the file with the ``position_units`` option."""
    if declared is not None and declared not in POSITION_UNITS:
        raise _fail(path, f"position units {declared!r} not understood (expected 'V' or 'm')")
    if option is not None and option not in POSITION_UNITS:
        raise _fail(path, f"position units {option!r} not understood (expected 'V' or 'm')")
    if declared is not None and option is not None and declared != option:
        raise _fail(path, f"position units are {declared!r} in the file but {option!r} was given")
    units = declared if declared is not None else option
    if units is None:
        raise _fail(path, "position units unknown: name the column position_V or position_m, or give --position-units")
    return units  # type: ignore[return-value]


def _check(path: Path, columns: dict[str, np.ndarray]) -> None:
    """The checks shared by both formats: lengths, emptiness, finiteness, time order."""
    lengths = {name: a.size for name, a in columns.items()}
    if len(set(lengths.values())) > 1:
        listing = ", ".join(f"{k} {v}" for k, v in lengths.items())
        raise _fail(path, f"columns have different lengths ({listing})")
    if lengths["time"] == 0:
        raise _fail(path, "log is empty (no samples)")
    for name, a in columns.items():
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise _fail(path, f"{name} has a non-finite value ({a[bad[0]]}) at sample {bad[0]}")
    steps = np.diff(columns["time"])
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        kind = "repeated" if steps[bad[0]] == 0 else "goes backwards"
        raise _fail(path, f"time {kind} at sample {i} (t = {float(columns['time'][i])!r} s); time stamps must increase")


def _read_hdf5(path: Path, position_units: str | None) -> QLogData:
    probe(path, "log file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise _fail(path, f"not a readable HDF5 file ({cause(exc)})") from None
    with reading(path, "log file"), f:
        columns: dict[str, np.ndarray] = {}
        for name in COLUMNS:
            if name not in f:
                raise _fail(path, f"missing dataset {name!r} (need {', '.join(COLUMNS)})")
            ds = f[name]
            if not isinstance(ds, h5py.Dataset):
                raise _fail(path, f"{name!r} is a group, not a dataset")
            if ds.ndim != 1:
                raise _fail(path, f"dataset {name!r} must be one-dimensional, has shape {ds.shape}")
            if ds.dtype.kind not in "iuf":
                raise _fail(path, f"dataset {name!r} is not numeric (dtype {ds.dtype})")
            columns[name] = np.asarray(ds[()], dtype=float)
        raw = f["position"].attrs.get("units")
    declared = raw.decode() if isinstance(raw, bytes) else (None if raw is None else str(raw))
    if declared is None and position_units is None:
        raise _fail(path, "dataset 'position' has no 'units' attribute ('V' or 'm')")
    units = _units(path, declared, position_units)
    _check(path, columns)
    return QLogData(path, columns["time"], columns["position"], units, columns["voltage"])


def _read_csv(path: Path, position_units: str | None) -> QLogData:
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        # Rows starting with '#' are comments (instrument notes), anywhere.
        rows = (row for row in reader if not (row and row[0].lstrip().startswith("#")))
        header = next(rows, None)
        if header is None:
            raise _fail(path, "log is empty (no header row)")
        names = [h.strip() for h in header]
        declared: str | None = None
        index: dict[str, int] = {}
        for i, name in enumerate(names):
            base, _, suffix = name.partition("_")
            if name in COLUMNS:
                index[name] = i
            elif base == "position" and suffix:
                index["position"] = i
                declared = suffix
        missing = [c for c in COLUMNS if c not in index]
        if missing:
            raise _fail(path, f"missing column {missing[0]!r} (header has {', '.join(names)})")
        units = _units(path, declared, position_units)
        data: dict[str, list[float]] = {c: [] for c in COLUMNS}
        for row in rows:
            if not row or all(not cell.strip() for cell in row):
                continue
            if len(row) != len(names):
                raise _fail(
                    path,
                    f"line {reader.line_num} has {len(row)} fields, the header has {len(names)} "
                    "(columns of different lengths)",
                )
            for c in COLUMNS:
                cell = row[index[c]].strip()
                try:
                    value = float(cell)
                except ValueError:
                    raise _fail(path, f"line {reader.line_num}: {c} {cell!r} is not a number") from None
                data[c].append(value)
    columns = {c: np.array(v, dtype=float) for c, v in data.items()}
    _check(path, columns)
    return QLogData(path, columns["time"], columns["position"], units, columns["voltage"])


def read_q_log(path: str | os.PathLike[str], position_units: str | None = None) -> QLogData:
    """Read an open-circuit log for identifying Q.

    Parameters
    ----------
    path : path-like
        ``.h5``/``.hdf5``/``.hdf`` (HDF5) or ``.csv`` file.
    position_units : {"V", "m"}, optional
        Units of the position column when the file does not declare them; if
        the file does, they must agree.

    Returns
    -------
    QLogData

    Raises
    ------
    InputFileError
        Missing file, unknown format, missing columns, columns of different
        lengths, an empty log, non-numeric, NaN or infinite values, or time
        stamps that are repeated or go backwards.
    """
    p = Path(path)
    if not p.exists() and not p.is_symlink():
        raise _fail(p, "no such file")
    problem = input_problem(p, "log")
    if problem is not None:
        raise InputFileError(problem)
    check_file_size(p, LOG_MB, "log")
    suffix = p.suffix.lower()
    if suffix in HDF5_SUFFIXES:
        return _read_hdf5(p, position_units)
    if suffix in CSV_SUFFIXES:
        try:
            return _read_csv(p, position_units)
        except UnicodeDecodeError as exc:
            raise _fail(p, f"not a UTF-8 text CSV ({exc.reason})") from exc
    raise _fail(p, f"unknown log format {p.suffix!r} (use .h5 or .csv)")


__all__ = ["POSITION_UNITS", "PositionUnits", "QLogData", "read_q_log"]
