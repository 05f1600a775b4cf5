"""The console entry point: imports nothing heavy before it can catch an interrupt.

``maglevctl`` (the console script) and ``python -m maglevctl`` start here, so
Ctrl-C while the command modules and their libraries are still importing
ends with one line and exit 130, not a traceback; and once the command has
finished, a late Ctrl-C cannot turn its exit code into a death by signal.
"""

from __future__ import annotations

import os
import signal
import sys


def _run() -> int:
    try:
        from maglevctl.cli.main import app  # lazy: inside the try, so Ctrl-C while importing exits 130

        app()
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    return 0


def main() -> None:
    """Run the ``maglevctl`` command line."""
    code = 130
    try:
        code = _run()
    except KeyboardInterrupt:
        sys.stderr.write("Error: interrupted\n")
    finally:
        # Nothing is left to interrupt: shutting down must end with this code.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if code == 130:
        # An interrupt that escaped code run through ``PyRun_*`` (an extension
        # module's initialisation, say) sets a flag that makes ``python -m``
        # end by re-raising SIGINT after a clean shutdown, whatever exit code
        # was asked for.  The command has already cleaned up after itself.
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    main()
