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
import faulthandler
import os
import signal
import time
from collections.abc import Iterator

import h5py

from maglevctl.domain.errors import InputFileError, MaglevError

#: What h5py (and reading its values) raises on a damaged or foreign file.
#: The first bytes of every HDF5 file written without a user block (h5py's default).
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

CORRUPT_ERRORS: tuple[type[BaseException], ...] = (
    OSError, KeyError, RuntimeError, ValueError, TypeError, IndexError, AttributeError, UnicodeDecodeError,
    OverflowError,
)

#: How long the child may read a file: a damaged attribute can send the HDF5
#: library into an endless loop (found by flipping one byte of a design).  A
#: sound file reads at far more than 2 MB/s, so the allowance is generous.
PROBE_BASE_S = 20.0
PROBE_S_PER_MB = 0.5

#: Polling of the child: first after 1 ms (a design reads in a few), then at most every 50 ms.
_FIRST_POLL_S = 0.001
_LAST_POLL_S = 0.05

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
    A child still reading after :data:`PROBE_BASE_S` plus
    :data:`PROBE_S_PER_MB` per MB (the library looping on a damaged
    attribute) is killed and the file refused the same way.
    Errors the child meets as exceptions are left to the caller's own read,
    which reports them in its words.  Without ``os.fork`` (Windows) this is a
    no-op.
    """
    if not hasattr(os, "fork"):
        return
    pid = os.fork()
    if pid == 0:  # the child: no output, no cleanup handlers, only the exit status counts
        try:
            faulthandler.disable()
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            _walk(path)
        except BaseException:  # noqa: BLE001 - reported by the parent's own read
            pass
        finally:
            os._exit(0)
    size_mb = os.stat(path).st_size / (1024.0 * 1024.0)
    deadline = time.monotonic() + PROBE_BASE_S + PROBE_S_PER_MB * size_mb
    pause = _FIRST_POLL_S
    try:
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            if time.monotonic() > deadline:
                raise InputFileError(f"corrupt {what}: {path} (the HDF5 library did not finish reading it within "
                                     f"{PROBE_BASE_S + PROBE_S_PER_MB * size_mb:.3g} s)")
            time.sleep(pause)
            pause = min(2.0 * pause, _LAST_POLL_S)
    except BaseException:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        raise
    if os.WIFSIGNALED(status):
        raise InputFileError(f"corrupt {what}: {path} (the HDF5 library crashed reading it, signal "
                             f"{os.WTERMSIG(status)})")


def check_readable(path: str | os.PathLike[str], what: str) -> None:
    """The whole file read once (:func:`probe` in a child, then in this process): a crash, a hang or an
    h5py error anywhere in it is ``corrupt <what>: <path> (<cause>)`` before any reader touches it."""
    probe(path, what)
    with reading(path, what):
        _walk(path)
