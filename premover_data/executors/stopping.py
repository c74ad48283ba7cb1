"""Stopping a run: Ctrl-C (SIGINT) or SIGTERM ends any stage within seconds, and whatever ends the main process ends
the processes it started.

Python raises KeyboardInterrupt wherever the main thread is when the signal lands, and an exception raised inside a
`__del__` or a weakref finaliser is printed and dropped ("Exception ignored in ..."): robosuite's and MuJoCo's GL
contexts are closed in `__del__`, so a Ctrl-C landing there was lost and the run went on. A raise inside the
`__init__` of such an object is no better: the half-built object's `__del__` fails on what `__init__` had not set yet
and prints its traceback (robosuite's render context: "'MjRenderContextOffscreen' object has no attribute 'con'").
Nor inside a function that swallows every exception (`hold_stops_in`): LIBERO's `ControlEnv.reset` retries in a
`finally: continue`, so a stop raised in it was lost and, the reset left half-done, it retried forever. So the
handler records the signal, raises `Stopped` unless it interrupted one of those, and the loops that take time (a
stage's jobs, an episode's steps, a replay's or a synthesis's frames, the local pool's wait) call `check()`, which
raises it: a stop that landed there stops the run at the next check, a step or a frame later. The CLI exits 128 + the
signal's number (130 for Ctrl-C).

Worker processes (the local executor's, VLA-Arena's simulator) ignore SIGINT, which a terminal sends to the whole
process group: their parent stops them. Each asks the kernel for SIGKILL when its parent dies
(`die_with_parent`), so a parent killed outright (SIGKILL, an out-of-memory kill) leaves no worker writing on.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import threading
from typing import Iterator

PR_SET_PDEATHSIG = 1  # linux/prctl.h

_requested: int | None = None  # the signal that asked this process to stop, once one has
_swallowing: set = set()  # the code of functions that swallow every exception raised in them (hold_stops_in)


class Stopped(BaseException):
    """The run was asked to stop by a signal (SIGINT: Ctrl-C, or SIGTERM). A BaseException, as KeyboardInterrupt is,
    so no `except Exception` stops it; not a KeyboardInterrupt, which click turns into "Aborted!" and exit 1."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    def __str__(self) -> str:
        return signal.Signals(self.signum).name


def _stop(signum, frame) -> None:
    global _requested
    _requested = signum
    if not unsafe_to_raise(frame):  # there, a raise would print a traceback: the next check() raises it
        raise Stopped(signum)


def hold_stops_in(function) -> None:
    """Declare that `function` swallows every exception raised while it runs: a stop that lands inside it is held
    for the next `check()`."""
    _swallowing.add(function.__code__)


def unsafe_to_raise(frame) -> bool:
    """Whether the interrupted code runs inside a `__del__` or a weakref finaliser, whose exceptions Python prints
    and drops, inside the `__init__` of an object that has a `__del__`, which a raise would leave half-built for
    that `__del__` to fail on, or inside a function `hold_stops_in` names."""
    import weakref

    while frame is not None:
        code = frame.f_code
        if code.co_name == "__del__" or code is weakref.finalize.__call__.__code__ or code in _swallowing:
            return True
        if code.co_name == "__init__" and hasattr(type(frame.f_locals.get("self")), "__del__"):
            return True
        frame = frame.f_back
    return False


def check() -> None:
    """Raise `Stopped` if a signal asked this process to stop, even one whose first raise was swallowed."""
    if _requested is not None:
        raise Stopped(_requested)


_depth = 0  # stoppable() blocks open (the CLI's around a stage's)


@contextlib.contextmanager
def stoppable() -> Iterator[None]:
    """SIGINT and SIGTERM stop the block (`Stopped`), with the handlers before it restored after it; a stop that was
    swallowed after the block's last check is raised as it ends. In the main thread only (a signal handler can be
    set nowhere else); elsewhere the block runs as it is."""
    global _requested, _depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    _depth += 1
    try:
        yield
        check()
    finally:
        _depth -= 1
        for s, handler in before.items():
            signal.signal(s, handler)
        if not _depth:
            _requested = None


def die_with_parent() -> None:
    """In a child process: SIGKILL when the parent dies, and Ctrl-C left to the parent (which stops its children).
    Also a `preexec_fn` for subprocess.Popen (it runs in the child before the new program)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the parent's end still closes the pipes the child reads
        pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def parent_gone(parent: int) -> bool:
    """Whether the process that started this one has gone already (before `die_with_parent` could take effect)."""
    return os.getppid() != parent
