"""Reading a build directory for the design review, every value with its provenance.

A value on the report page is a :class:`Val`: the number (or string, or
array) and ``src``, the address of the artefact it was read from.  The
address grammar is a contract (docs/report.md), used by the page's
``data-src`` attributes and by the browser test that checks the page against
the artefacts::

    check.json#/platform_poles/3/0              JSON file, RFC 6901 pointer
    design.h5:/remote/theta                     HDF5 dataset (scalar or whole array)
    design.h5:/remote/F[0,3]                    an element of an HDF5 dataset
    design.h5:/local/maglev1@gamma              HDF5 attribute
    design.h5:/remote@theta_per_delay#/1        JSON text in an HDF5 attribute, pointer into it
    design.h5:/plant/spec_resolved_json#/mass   JSON text in an HDF5 dataset, pointer into it
    codegen/plain/labview/local_maglev1_sos.tsv[1,3]   element of a tab-separated table

Nothing here computes a result: it reads, and says where from.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import h5py

from maglevctl.domain.errors import InputFileError
from maglevctl.io.hdf5 import HDF5_SIGNATURE, check_readable


def _escape(key: Any) -> str:
    """One RFC 6901 reference token."""
    return str(key).replace("~", "~0").replace("/", "~1")


@dataclass(frozen=True)
class Val:
    """A value read from an artefact, with the address it was read from.

    ``pointer`` is True when ``src`` ends in a JSON pointer (children are
    ``/key``), False when it names an array (children are ``[i,j]``).
    """

    value: Any
    src: str
    pointer: bool = True

    def __getitem__(self, key: Any) -> Val:
        if self.pointer:
            return Val(self.value[key], f"{self.src}/{_escape(key)}", True)
        idx = key if isinstance(key, tuple) else (key,)
        element = np.asarray(self.value)[idx]
        if isinstance(element, np.generic):
            element = element.item()
        return Val(element, f"{self.src}[{','.join(str(int(i)) for i in idx)}]", False)

    def get(self, key: Any) -> Val | None:
        """The child ``key``, or None when absent (JSON objects only)."""
        if isinstance(self.value, dict) and key in self.value:
            return self[key]
        return None

    def items(self) -> list[tuple[str, Val]]:
        """(key, child) of a JSON object, in the file's order."""
        return [(k, self[k]) for k in self.value]

    def elements(self) -> list[Val]:
        """The children of a JSON list or a 1-D array."""
        if self.pointer:
            return [self[i] for i in range(len(self.value))]
        return [self[i] for i in range(np.asarray(self.value).shape[0])]

    def __len__(self) -> int:
        return len(self.value)


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


class ArtefactDir:
    """A build directory as ``pipeline`` (or ``make demo``) lays it out, read lazily.

    Parameters
    ----------
    root : Path
        The directory.  Missing artefacts are not errors: each section of
        the report renders what is there.
    """

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputFileError(f"{self.root}: no such build directory")
        self._json: dict[str, Any] = {}
        # One view per HDF5 artefact: a view reads its whole file once when made (the corrupt-file check).
        self._h5: dict[str, H5View] = {}

    def exists(self, rel: str) -> bool:
        return (self.root / rel).is_file()

    def glob(self, pattern: str) -> list[str]:
        """Relative paths (POSIX) of the files matching ``pattern``, sorted."""
        return sorted(p.relative_to(self.root).as_posix() for p in self.root.glob(pattern) if p.is_file())

    def json(self, rel: str) -> Val | None:
        """A JSON artefact as a :class:`Val`, or None when absent."""
        if rel not in self._json:
            path = self.root / rel
            if not path.is_file():
                return None
            try:
                self._json[rel] = json.loads(path.read_text(encoding="utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise InputFileError(f"{path}: not a JSON artefact ({exc})") from None
        return Val(self._json[rel], f"{rel}#", True)

    def tsv(self, rel: str) -> Val | None:
        """A tab-separated numeric table (codegen's LabVIEW tables) as a 2-D array, or None."""
        path = self.root / rel
        if not path.is_file():
            return None
        rows = [[float(x) for x in line.split("\t")] for line in path.read_text(encoding="utf-8").splitlines() if line]
        return Val(np.array(rows, dtype=float), rel, False)

    def h5(self, rel: str) -> H5View | None:
        """An HDF5 artefact, or None when absent."""
        if rel not in self._h5:
            path = self.root / rel
            if not path.is_file():
                return None
            self._h5[rel] = H5View(path, rel)
        return self._h5[rel]

    def files(self, exclude: tuple[str, ...] = ()) -> list[tuple[str, int, str]]:
        """(relative path, size in bytes, sha256) of every file below the root, sorted.

        Hidden files (an interrupted atomic write's temporary) and ``exclude``
        are left out.
        """
        out = []
        for p in sorted(self.root.rglob("*")):
            rel = p.relative_to(self.root).as_posix()
            if not p.is_file() or any(part.startswith(".") for part in rel.split("/")) or rel in exclude:
                continue
            out.append((rel, p.stat().st_size, sha256_file(p)))
        return out


class H5View:
    """Read access to one HDF5 artefact, values returned as :class:`Val`."""

    def __init__(self, path: Path, rel: str) -> None:
        self.path = path
        self.rel = rel

        with open(path, "rb") as fh:
            signed = fh.read(len(HDF5_SIGNATURE)) == HDF5_SIGNATURE
        if not signed:
            raise InputFileError(f"{path}: not an HDF5 file")
        # A damaged traces or design file is one line before the page reads any of it.
        check_readable(path, "traces file" if rel.startswith("traces") else "design file")

    def _file(self) -> Any:
        return h5py.File(self.path, "r")

    def has(self, name: str) -> bool:
        with self._file() as f:
            return name in f

    def keys(self, group: str) -> list[str]:
        """Member names of a group, in the file's order; [] when absent."""
        with self._file() as f:
            return list(f[group].keys()) if group in f else []

    def is_group(self, name: str) -> bool:
        with self._file() as f:
            return name in f and isinstance(f[name], h5py.Group)

    def data(self, name: str) -> Val:
        """A dataset: scalars as Python numbers, strings decoded, arrays as numpy arrays."""
        with self._file() as f:
            raw = f[name][()]
        if isinstance(raw, bytes):
            raw = raw.decode("utf-8")
        elif isinstance(raw, np.generic):
            raw = raw.item()
        return Val(raw, f"{self.rel}:/{name.strip('/')}", False)

    def data_json(self, name: str) -> Val:
        """A dataset holding JSON text, parsed; children addressed by pointer."""
        text = self.data(name)
        return Val(json.loads(text.value), f"{text.src}#", True)

    def attr(self, name: str, key: str) -> Val | None:
        """An attribute (None when absent): numbers as Python numbers, strings as str."""
        with self._file() as f:
            obj = f[name] if name not in ("", "/") else f
            if key not in obj.attrs:
                return None
            raw = obj.attrs[key]
        if isinstance(raw, bytes):
            raw = raw.decode("utf-8")
        elif isinstance(raw, np.generic):
            raw = raw.item()
        where = "/" + name.strip("/") if name.strip("/") else ""
        return Val(raw, f"{self.rel}:{where}@{key}", False)

    def attr_json(self, name: str, key: str) -> Val | None:
        """An attribute holding JSON text, parsed; children addressed by pointer."""
        a = self.attr(name, key)
        if a is None:
            return None
        return Val(json.loads(a.value), f"{a.src}#", True)

    def attrs(self, name: str) -> list[tuple[str, Val]]:
        """Every attribute of ``name`` (file order) as (key, Val)."""
        with self._file() as f:
            obj = f[name] if name not in ("", "/") else f
            keys = list(obj.attrs.keys())
        return [(k, self.attr(name, k)) for k in keys]  # type: ignore[misc]

    def members(self, group: str) -> list[tuple[str, str, tuple[int, ...]]]:
        """(name, 'group' | 'dataset', shape) of a group's direct members."""
        out = []
        with self._file() as f:
            if group not in f:
                return []
            for k, obj in f[group].items():
                if isinstance(obj, h5py.Group):
                    out.append((k, "group", ()))
                else:
                    out.append((k, "dataset", tuple(obj.shape)))
        return out
