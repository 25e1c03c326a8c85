"""SIGINT and SIGTERM as :class:`~headadapt_cli.errors.Interrupted`; the sections they wait for.

The command's entry installs :func:`on_signal`: the run unwinds, and its ``finally`` blocks remove
temporary outputs and locks. A few steps must never be cut in half (taking a lock, a rename, the
exchange of an old output for a new one): they run inside :func:`held`, and a signal that arrives
there is acted on as the section ends.

Blocking the signals with ``pthread_sigmask`` alone does not hold them: it blocks them for the
calling thread only, and as soon as the process has another thread (numpy's BLAS starts some at
import), the kernel delivers the signal there and Python still runs the handler in the main thread,
inside the section. So the handler itself defers while a section is held; the mask stays as well,
for handlers other than this one (a library caller's ``KeyboardInterrupt``) in a one-thread process.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass

from headadapt_cli.errors import Interrupted

SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: held sections entered and not yet left; the signal that arrived meanwhile; the signal the run
#: is unwinding for (``None``: not unwinding)
_FRESH = {"held": 0, "pending": None, "signum": None}
_state: dict = dict(_FRESH)


def _unwind(signum: int) -> None:
    _state["signum"] = signum
    raise Interrupted(signum)


def on_signal(signum: int, frame: object) -> None:
    """The handler: raise :class:`Interrupted`, or note it for the end of the held section."""
    if _state["signum"] is not None:  # the clean-up of the first one is running: let it finish
        return
    if _state["held"]:
        if _state["pending"] is None:
            _state["pending"] = signum
        return
    _unwind(signum)


def check() -> None:
    """Raise :class:`Interrupted` again if a signal arrived in this run: called before an output
    is put in place, so that no output is committed after a signal even where a library caught
    the exception the handler raised (C code that checks for signals and clears the error), and
    where one waits unseen: deferred by a held section, or blocked in every thread (a thread
    inherits the mask of the one that started it)."""
    if _state["signum"] is None:
        try:
            waiting = signal.sigpending() & set(SIGNALS)
        except (AttributeError, OSError):
            waiting = set()
        if _state["pending"] is not None:
            waiting.add(_state["pending"])
        if waiting:
            _unwind(min(waiting))
    else:
        raise Interrupted(_state["signum"])


@dataclass(frozen=True)
class Previous:
    """What :func:`install` replaced: the handlers, and the main thread's signal mask."""

    handlers: dict
    mask: frozenset | None


def install() -> Previous:
    """Install :func:`on_signal` for SIGINT and SIGTERM, and unblock them (a process started
    with them blocked, which the mask of its parent's thread decides, would never see them)."""
    _state.update(_FRESH)
    if threading.current_thread() is not threading.main_thread():
        return Previous({}, None)  # only the main thread handles signals: leave them alone
    handlers = {sig: signal.signal(sig, on_signal) for sig in SIGNALS}
    try:
        mask = frozenset(signal.pthread_sigmask(signal.SIG_UNBLOCK, set(SIGNALS)))
    except (AttributeError, OSError):
        mask = None
    return Previous(handlers, mask)


def restore(previous: Previous) -> None:
    """Put back what :func:`install` replaced; the run is over (its signal too)."""
    _state.update(_FRESH)
    for sig, handler in previous.handlers.items():
        signal.signal(sig, handler)
    if previous.mask is not None:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous.mask)


@contextlib.contextmanager
def held() -> Iterator[None]:
    """SIGINT/SIGTERM wait until the block is done (a rename is finished or not started).

    Only the main thread's sections count: Python runs signal handlers in the main thread, so a
    section in another thread is never cut by :func:`on_signal`."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, set(SIGNALS))
    except (AttributeError, ValueError, OSError):
        old = None
    _state["held"] += 1
    try:
        yield
    finally:
        _state["held"] -= 1
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)  # a blocked one is handled here
        if not _state["held"] and _state["pending"] is not None:
            signum, _state["pending"] = _state["pending"], None
            if _state["signum"] is None:
                _unwind(signum)
