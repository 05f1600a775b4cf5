"""Atomic, never-silently-overwriting file output.

Every artefact is written to a temporary file in the destination directory and
renamed over the target only once it is complete, so a crash or an error never
leaves a partial artefact behind.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from maglevctl.domain.errors import OutputError
from maglevctl.io.output import refuse_special


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    On any exception the temporary file is removed and ``target`` is untouched.
    """
    target = Path(target)
    if target.is_dir():
        raise OutputError(f"{target}: is a directory, not a file path")
    # Only new paths and regular files are written: never a device, a FIFO or a socket (whatever
    # --force said), and a symlink to a regular file is followed, so the link stays a link.
    refuse_special(target)
    if target.is_symlink():
        target = Path(os.path.realpath(target))
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix or ".tmp", dir=target.parent)
    except (FileExistsError, NotADirectoryError):
        raise OutputError(f"{target}: a parent of it is a file, not a directory") from None
    except PermissionError:
        raise OutputError(f"{target}: permission denied") from None
    except OSError as exc:
        # /proc, a read-only or full file system: name the user's path, never the temporary file.
        raise OutputError(f"{target}: cannot write it ({exc.strerror or exc})") from None
    os.close(fd)
    tmp = Path(tmp_name)
    # mkstemp creates 0600; artefacts get the mode an ordinary open() would
    # give (0666 less the umask), or keep the mode of the file they replace.
    try:
        mode = target.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    os.chmod(tmp, mode)
    try:
        try:
            yield tmp
        except OSError as exc:
            if not _about(exc, tmp):
                raise
            # Writing the temporary file failed (no space, quota, I/O error): name the target.
            raise OutputError(f"{target}: cannot write it ({exc.strerror or _without(exc, tmp, target)})") from None
        try:
            os.replace(tmp, target)
        except OSError as exc:
            # Name the target, never the temporary file.
            raise OutputError(f"{target}: cannot write it ({exc.strerror})") from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def _about(exc: OSError, tmp: Path) -> bool:
    """True if ``exc`` is about the temporary file (its filename, or h5py's message naming it)."""
    names = {str(exc.filename), str(exc.filename2)}
    return str(tmp) in names or str(tmp) in str(exc)


def _without(exc: OSError, tmp: Path, target: Path) -> str:
    """``exc``'s message with the temporary file's name replaced by the target's."""
    return str(exc).replace(str(tmp), str(target))


def atomic_write_bytes(target: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``target`` atomically."""
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(target: str | os.PathLike[str], text: str) -> None:
    """Write UTF-8 ``text`` to ``target`` atomically (``\\n`` line endings)."""
    atomic_write_bytes(target, text.encode("utf-8"))
