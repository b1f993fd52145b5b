"""A stop on Ctrl-C or ``kill`` (SIGINT, SIGTERM) at the end of a block, not in the middle of one (issue 16).

Python raises :class:`KeyboardInterrupt` at whatever bytecode runs when SIGINT arrives.  Inside the
loop of ``cosim run`` that is often a compiled (numba) kernel calling back into Python, and numba
then reports a ``SystemError`` ("returned a result with an exception set") with the interrupt only
in its ``__cause__``: the run ended with exit code 1 and that error instead of 130 and a clean
partial file (seen in CI).  SIGTERM, which batch schedulers (SLURM, Kubernetes) send before they kill
a job, ended the process with no clean-up at all.

:class:`StopOnSignal` takes both signals while the loop runs: the first one only records that a stop
was asked for, the loop ends the block it is in, writes a checkpoint of that step (so ``--resume``
loses nothing) and raises :class:`Interrupted` (a :class:`KeyboardInterrupt`); a second signal
stops at once, as Python's own handler would.  The previous handlers come back on exit.  Outside
the main thread (a study's worker threads) signals cannot be taken and the guard does nothing.

Outside the loop (set-up, finish, ``cosim study``, ``cosim traffic``) :class:`TerminateAsInterrupt`, which the
command line holds around every command, makes SIGTERM raise :class:`Interrupted` at once, as Ctrl-C raises
:class:`KeyboardInterrupt`: the same clean-up runs (a partial file marked incomplete, a study's Dask cluster
closed and its lock released) instead of the process vanishing.
"""

from __future__ import annotations

import logging
import signal
import threading
from types import FrameType, TracebackType
from typing import Any, Self

log = logging.getLogger(__name__)

SIGNALS: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)
"""The signals taken: Ctrl-C and the polite ``kill``."""


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal at the end of a block.

    Parameters
    ----------
    signum
        The signal's number.
    message
        Where the run stopped.
    """

    def __init__(self, signum: int, message: str) -> None:
        super().__init__(message)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        """The shell's code of a process ended by the signal: ``128 + signum`` (130 for SIGINT)."""
        return 128 + self.signum


def signal_name(signum: int) -> str:
    """``"SIGINT"`` for 2 and so on (the number when the platform has no name for it)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return str(signum)


def interrupt_in(exc: BaseException) -> KeyboardInterrupt | None:
    """The :class:`KeyboardInterrupt` ``exc`` is or was caused by (``__cause__``, ``__context__``), if any.

    A SIGINT that arrives while a numba kernel calls back into Python surfaces as a ``SystemError``
    whose chain holds the interrupt; outside :class:`StopOnSignal` (set-up, finish) that can still
    happen, and the command line reports it as the interrupt it is.
    """
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


class StopOnSignal:
    """Context manager: SIGINT and SIGTERM ask the loop to stop at the end of its block.

    Attributes
    ----------
    signum
        The first signal received (None: none yet).
    active
        Whether the handlers are installed (False outside the main thread).
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.active = False
        self._previous: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        """A stop was asked for."""
        return self.signum is not None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is not None:  # the second signal: stop now
            self.restore()
            raise Interrupted(signum, f"{signal_name(signum)} received twice: stopped at once")
        self.signum = signum
        log.warning("%s: stopping at the end of this block (send it again to stop at once)", signal_name(signum))

    def interrupted(self, where: str) -> Interrupted:
        """The exception that ends the run after a requested stop, saying ``where`` it stopped."""
        assert self.signum is not None
        return Interrupted(self.signum, f"{signal_name(self.signum)}: stopped {where}")

    def __enter__(self) -> Self:
        if threading.current_thread() is not threading.main_thread():
            return self
        for s in SIGNALS:
            self._previous[s] = signal.signal(s, self._handle)
        self.active = True
        return self

    def restore(self) -> None:
        """Put the previous handlers back (idempotent)."""
        for s, h in self._previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        self._previous.clear()
        self.active = False

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.restore()


class TerminateAsInterrupt:
    """Context manager: SIGTERM raises :class:`Interrupted` at once (as Python's SIGINT handler raises
    :class:`KeyboardInterrupt`), so that ``finally`` blocks and the partial-file marking run; the previous
    handler comes back on exit.  Does nothing outside the main thread."""

    def __init__(self) -> None:
        self._previous: Any = None
        self.active = False

    @staticmethod
    def _handle(signum: int, frame: FrameType | None) -> None:
        raise Interrupted(signum, f"{signal_name(signum)} received")

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGTERM, self._handle)
            self.active = True
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.active:
            signal.signal(signal.SIGTERM, self._previous if self._previous is not None else signal.SIG_DFL)
            self.active = False
