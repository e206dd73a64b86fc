"""Stop cleanly on SIGINT and SIGTERM: both raise a :class:`KeyboardInterrupt` in the main thread.

SIGINT raises :class:`Interrupted` and SIGTERM (what ``timeout``, schedulers and Docker send)
raises :class:`Terminated`; both are :class:`KeyboardInterrupt` subclasses, so code that turns a
Ctrl-C into a partial result (the pipeline's loop) does the same for either signal.

- :func:`handle_signals` installs the handlers for the life of a command and remembers the first
  signal (:func:`received`), so that the command can never end as a success after one;
- :func:`deferred` holds signals back while a few steps must not be cut in half (renaming a
  results folder into place) and raises the held one when they are done;
- :func:`checkpoints` holds signals back from its first call on and raises them only from that
  call (the pipeline's per-chunk callback): a signal during the loop stops the loop at a chunk
  boundary, and one after the loop waits until the outputs are in place;
- :func:`raise_again` raises a signal that was caught to save a partial result once that result
  is in place (``fusion_slam.atomic.staged_dir``), so that nothing more runs after it.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}  # 128 + the signal number, as shells do


class Interrupted(KeyboardInterrupt):
    """A signal (SIGINT unless a subclass says otherwise) stopped the command."""

    signum: int = signal.SIGINT


class Terminated(Interrupted):
    """SIGTERM stopped the command."""

    signum = signal.SIGTERM


class _State:
    def __init__(self) -> None:
        self.received: int | None = None  # the first signal seen
        self.pending: int | None = None  # a signal held back by deferred() / checkpoints()
        self.depth = 0  # nesting of the scopes that hold signals back
        self.kept: list[Path] = []  # outputs put in place after a signal arrived (keep())
        self.raised_again = False  # raise_again() has raised the received signal
        self.loop_scopes = 0  # checkpoints() scopes: their caller reports the signal itself
        self.unraisable_hook = sys.unraisablehook  # the one handle_signals() replaced


_state = _State()


def _exception(signum: int) -> Interrupted:
    return Terminated() if signum == signal.SIGTERM else Interrupted()


def _handler(signum: int, frame) -> None:
    if _state.received is None:
        _state.received = signum
    if _in_unraisable_hook(frame):  # raised here, it would be swallowed as well: once more, later
        _send_later(signum)
        return
    if _state.depth > 0:
        _state.pending = _state.pending or signum
        return
    raise _exception(signum)


@contextlib.contextmanager
def handle_signals() -> Iterator[None]:
    """Install the SIGINT / SIGTERM handlers (in the main thread; elsewhere nothing changes) and
    restore the earlier ones on exit. A SIGINT that the parent process set to be ignored (a
    background job) stays ignored. Worker processes forked meanwhile inherit the handlers."""
    _state.__init__()
    earlier = {}
    if threading.current_thread() is not threading.main_thread():
        yield  # Python delivers signals to the main thread only
        return
    for signum in (signal.SIGINT, signal.SIGTERM):
        current = signal.getsignal(signum)
        if signum == signal.SIGINT and current == signal.SIG_IGN:
            continue
        earlier[signum] = current
        signal.signal(signum, _handler)
    _state.unraisable_hook = unraisable_hook = sys.unraisablehook
    sys.unraisablehook = _unraisable
    try:
        yield
    finally:
        sys.unraisablehook = unraisable_hook
        for signum, handler in earlier.items():
            signal.signal(signum, handler)


def _unraisable(unraisable) -> None:
    """A signal that arrived while Python ran a finalizer (``__del__``, a weakref callback) is
    swallowed there ("Exception ignored in ..."): send it again, to be raised at the next step
    outside this hook."""
    if isinstance(unraisable.exc_value, Interrupted):
        _send_later(unraisable.exc_value.signum)
        return
    _state.unraisable_hook(unraisable)


def _in_unraisable_hook(frame) -> bool:
    """True when ``frame`` (where a signal interrupted the main thread) runs inside
    :func:`_unraisable`."""
    while frame is not None:
        if frame.f_code is _unraisable.__code__:
            return True
        frame = frame.f_back
    return False


def _send_later(signum: int) -> None:
    """Send ``signum`` to this process again from another thread, after this call returns.
    ``signal.raise_signal`` here would run the handler at the hook's next bytecode, where its
    exception is swallowed once more; the thread's signal reaches the handler when the main
    thread next checks for signals (should that still be inside the hook, the handler sends it
    once more)."""

    def send() -> None:
        time.sleep(0.001)  # the main thread returns from the hook meanwhile
        os.kill(os.getpid(), signum)

    threading.Thread(target=send, daemon=True).start()


def received() -> int | None:
    """The first signal seen since :func:`handle_signals` started (None when there was none)."""
    return _state.received


def exit_code(signum: int) -> int:
    """The exit status for a command stopped by ``signum`` (130 for SIGINT, 143 for SIGTERM)."""
    return EXIT_CODES.get(signum, 128 + int(signum))


def keep(path: str | Path) -> None:
    """Note that ``path`` was put in place after a signal arrived (a result kept, maybe partial)."""
    _state.kept.append(Path(path))


def kept() -> list[Path]:
    """The outputs :func:`keep` noted since :func:`handle_signals` started."""
    return list(_state.kept)


def raise_again() -> None:
    """Raise the received signal once more (once), for code that caught it to save a partial
    result (the pipeline's loop) and then went on: called when that result is in place, so a
    command with more to do (the next run of a demo) stops there. Not inside a
    :func:`checkpoints` scope, whose caller reports the partial result itself."""
    if _state.received is not None and not _state.raised_again and _state.loop_scopes == 0:
        _state.raised_again = True
        raise _exception(_state.received)


def _raise_pending() -> None:
    signum, _state.pending = _state.pending, None
    if signum is not None:
        raise _exception(signum)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT / SIGTERM back inside the block; a held signal is raised when the block ends
    normally (after an exception it is only remembered: :func:`received` still tells)."""
    _state.depth += 1
    try:
        yield
    finally:
        _state.depth -= 1
    if _state.depth == 0:
        _raise_pending()


@contextlib.contextmanager
def checkpoints() -> Iterator[Callable[..., None]]:
    """Yield a callback (any arguments, e.g. the pipeline's ``on_chunk``): until its first call
    signals act at once; from then on they are held back and raised only from the callback (a
    loop that calls it stops at a step boundary), and one held when the block ends is raised
    then (the outputs written after the loop are not cut in half)."""
    started = False
    _state.loop_scopes += 1

    def check(*_args) -> None:
        nonlocal started
        if not started:
            started = True
            _state.depth += 1
        _raise_pending()

    try:
        yield check
    finally:
        _state.loop_scopes -= 1
        if started:
            _state.depth -= 1
    if _state.depth == 0:
        _raise_pending()
