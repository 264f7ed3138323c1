"""Ctrl-C and SIGTERM for the long-running processes (nodes, emulator): one request to stop, then quiet.

A terminal's Ctrl-C goes to the whole process group and ``ros2 launch`` sends its own SIGINT a
few ms later, so every process here gets two. The first only asks the loop to stop; the
process then ends on its own with its own exit code.
"""

from __future__ import annotations

import signal
from collections.abc import Callable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def on_stop(ask: Callable[[int], object]) -> None:
    """Call ``ask(signum)`` (from the main thread, between bytecodes) at each SIGINT / SIGTERM."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda signum, _frame: ask(signum))


def ignore_from_now() -> None:
    """Ignore further SIGINT / SIGTERM once the process has stopped cleanly and is on its way out.

    Python's finalisation puts SIG_DFL back for every handler it set but leaves SIG_IGN alone
    (CPython Modules/signalmodule.c, _PySignal_Fini): without this, launch's SIGINT that follows
    the terminal's by a few ms killed a process that had already stopped cleanly (exit -2).
    """
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
