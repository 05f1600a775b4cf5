"""All or nothing for a run that writes many artefacts (``pipeline``).

:class:`OutputTransaction` moves the earlier versions of the paths a run
will write aside (a rename inside the output directory: instant, same file
system) before the run starts.  If the run fails or is interrupted, what it
wrote is removed and the earlier versions are moved back, so the directory
is as it was; if it succeeds, the earlier versions are deleted.

Paths are taken as the caller gives them, like every path of the command
line (a relative one is relative to the working directory, not to the
output directory), and made absolute once, so ``pipeline -o build`` rolls
back ``build/check.json`` and not ``build/build/check.json``.  While the
earlier versions are put back, Ctrl-C is held off, so a second interrupt
cannot leave the folder half restored.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType

from maglevctl.domain.errors import OutputError


class OutputTransaction:
    """Context manager: ``with OutputTransaction(out, paths): ...`` restores ``paths`` on any exception.

    Parameters
    ----------
    directory : Path
        The run's output directory (created if missing; removed again on
        failure if this transaction created it and it is empty).
    paths : iterable of Path
        Files or folders inside ``directory`` the run writes, absolute or
        relative to the working directory (as the command line gives them).

    Raises
    ------
    ValueError
        A path that is not inside ``directory`` (a caller's mistake: it
        would be neither backed up nor removed where the run writes it).
    """

    def __init__(self, directory: Path, paths: Iterable[Path]) -> None:
        self.directory = Path(directory).absolute()
        self.paths = [Path(p).absolute() for p in paths]
        outside = [str(p) for p in self.paths if self.directory not in p.parents]
        if outside:
            raise ValueError(f"OutputTransaction: {', '.join(outside)} not inside {self.directory}")
        self._created: list[Path] = []
        self._backup: Path | None = None
        self._moved: list[tuple[Path, Path]] = []

    def __enter__(self) -> OutputTransaction:
        missing = []
        d = self.directory
        while not d.exists():
            missing.append(d)
            d = d.parent
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{self.directory}: cannot create the output directory ({exc.strerror})") from None
        self._created = missing
        self._backup = Path(tempfile.mkdtemp(prefix=".maglevctl-previous-", dir=self.directory))
        try:
            # Renames only (instant): an interrupt waits until every earlier version is aside.
            with _interrupts_held():
                for i, p in enumerate(self.paths):
                    if p.exists() or p.is_symlink():
                        aside = self._backup / f"{i}-{p.name}"
                        os.replace(p, aside)
                        self._moved.append((p, aside))
        except BaseException:
            # The body never runs, so __exit__ will not: put back what was moved aside here.
            with _interrupts_held():
                self._put_back()
            raise
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        assert self._backup is not None
        if kind is None:
            shutil.rmtree(self._backup, ignore_errors=True)
            return
        with _interrupts_held():
            self._roll_back()

    def _roll_back(self) -> None:
        """Remove what the run wrote, put the earlier versions back, remove the folders the run made."""
        assert self._backup is not None
        for p in self.paths:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            elif p.exists() or p.is_symlink():
                p.unlink(missing_ok=True)
        self._put_back()

    def _put_back(self) -> None:
        """Move the earlier versions back, drop the backup folder and the folders the run made."""
        assert self._backup is not None
        for p, aside in self._moved:
            p.parent.mkdir(parents=True, exist_ok=True)
            os.replace(aside, p)
        shutil.rmtree(self._backup, ignore_errors=True)
        # Folders the run made for its artefacts (plots/local, codegen/plain/c, ...), then the output folder.
        for p in sorted({q for path in self.paths for q in path.parents if self.directory in q.parents},
                        key=lambda q: len(q.parts), reverse=True):
            _rmdir_if_empty(p)
        for d in self._created:
            _rmdir_if_empty(d)


class _interrupts_held:
    """Context manager: SIGINT is deferred (not lost) while the body runs, then re-delivered.

    Only the main thread can set signal handlers; elsewhere the body runs as is.
    """

    def __enter__(self) -> None:
        self._pending = False
        self._previous = None
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._defer)

    def _defer(self, signum: int, frame: object) -> None:
        self._pending = True

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            if self._pending:
                raise KeyboardInterrupt


def _rmdir_if_empty(path: Path) -> None:
    try:
        path.rmdir()
    except OSError:
        pass
