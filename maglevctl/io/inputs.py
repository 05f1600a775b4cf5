"""Input files are regular files: a FIFO, a device or a folder is refused before it is opened.

Reading ``/dev/zero`` or a FIFO nobody writes to never ends (the size
limits see a length of 0), so every input a command reads -- the plant
spec, an explicit model's CSV file, a design, a log, a delay trace -- is
checked here first, with one line naming the path and what it is.
"""

from __future__ import annotations

import os
from pathlib import Path

from maglevctl.domain.errors import InputFileError
from maglevctl.io.output import file_type


def input_problem(path: str | os.PathLike[str], what: str) -> str | None:
    """Why ``path`` cannot be read as a ``what`` (one line, naming the path), or None if it is a regular file."""
    path = Path(path)
    if path.is_dir():
        return f"{path}: is a directory, not a {what}"
    special = file_type(path)
    if special is not None:
        return f"{path}: is {special}, not a {what} (only regular files are read)"
    if not path.exists():
        return f"{path}: no such file (a {what})"
    return None


def require_input_file(path: str | os.PathLike[str], what: str, error: type[Exception] = InputFileError) -> Path:
    """Return ``path`` if it is a regular file (symlinks followed); raise ``error`` naming it otherwise."""
    problem = input_problem(path, what)
    if problem is not None:
        raise error(problem)
    return Path(path)
