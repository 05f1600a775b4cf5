"""Reading HDF5 inputs (designs, traces, logs) that may be damaged or foreign.

h5py reports a damaged file in many ways: ``OSError`` (a bad signature, a
truncated file, a checksum), ``KeyError`` (an object whose header cannot be
read: "incorrect metadata checksum", "bad object header version number"),
``RuntimeError``, ``ValueError`` or ``TypeError`` (a message of the wrong
type), and decoding errors for attribute text.  :func:`reading` turns any of
them into one line, ``corrupt <what>: <path> (<cause>)``, exit 2, instead of
an internal error.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

from maglevctl.domain.errors import InputFileError, MaglevError

#: What h5py (and reading its values) raises on a damaged or foreign file.
CORRUPT_ERRORS: tuple[type[BaseException], ...] = (
    OSError, KeyError, RuntimeError, ValueError, TypeError, IndexError, AttributeError, UnicodeDecodeError,
    OverflowError,
)

#: Longest cause quoted from h5py's message (its messages can run to several lines).
_CAUSE_CHARS = 160


def cause(exc: BaseException) -> str:
    """The first line of an exception's message, shortened for one error line."""
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    text = " ".join(text.split()) or type(exc).__name__
    return text if len(text) <= _CAUSE_CHARS else text[:_CAUSE_CHARS - 3] + "..."


@contextlib.contextmanager
def reading(path: str | os.PathLike[str], what: str) -> Iterator[None]:
    """Turn h5py's errors inside the block into ``InputFileError("corrupt <what>: <path> (<cause>)")``.

    maglevctl's own errors (a missing dataset it names) pass unchanged.
    """
    try:
        yield
    except MaglevError:
        raise
    except CORRUPT_ERRORS as exc:
        raise InputFileError(f"corrupt {what}: {path} ({cause(exc)})") from None


def _walk(path: str | os.PathLike[str]) -> None:
    """Open ``path`` and read every attribute and dataset in it (what any reader of it may touch)."""
    import h5py

    with h5py.File(path, "r") as f:
        def visit(_name: str, obj: object) -> None:
            for key in obj.attrs:  # type: ignore[attr-defined]
                obj.attrs[key]  # type: ignore[attr-defined]
            if isinstance(obj, h5py.Dataset):
                obj[()]

        for key in f.attrs:
            f.attrs[key]
        f.visititems(visit)


def probe(path: str | os.PathLike[str], what: str) -> None:
    """Read the whole file once in a forked child: refuse it if the HDF5 library crashes on it.

    A damaged file can crash the HDF5 C library itself (a segmentation fault
    on one flipped byte of an object header), which no exception handler in
    this process would see.  The child reads everything and exits; if a
    signal ends it, the file is refused as corrupt, one line and exit 2.
    Errors the child meets as exceptions are left to the caller's own read,
    which reports them in its words.  Without ``os.fork`` (Windows) this is a
    no-op.
    """
    if not hasattr(os, "fork"):
        return
    pid = os.fork()
    if pid == 0:  # the child: no output, no cleanup handlers, only the exit status counts
        try:
            import faulthandler

            faulthandler.disable()
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            _walk(path)
        except BaseException:  # noqa: BLE001 - reported by the parent's own read
            pass
        finally:
            os._exit(0)
    try:
        _, status = os.waitpid(pid, 0)
    except BaseException:
        with contextlib.suppress(OSError):
            os.kill(pid, 9)
            os.waitpid(pid, 0)
        raise
    if os.WIFSIGNALED(status):
        raise InputFileError(f"corrupt {what}: {path} (the HDF5 library crashed reading it, signal "
                             f"{os.WTERMSIG(status)})")
