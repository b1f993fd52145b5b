"""The stop on SIGINT/SIGTERM at the end of a block (cosim.pipeline.stop, issue 16)."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from cosim.pipeline.stop import Interrupted, StopOnSignal, interrupt_in


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_the_first_signal_asks_the_second_stops_and_the_handlers_come_back(signum: int) -> None:
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with StopOnSignal() as stop:
        assert stop.active and not stop.requested
        os.kill(os.getpid(), signum)  # the handler runs at the next bytecode: no exception
        for _ in range(1000):
            if stop.requested:
                break
        assert stop.signum == signum
        exc = stop.interrupted("after step 7")
        assert isinstance(exc, KeyboardInterrupt) and exc.exit_code == 128 + signum
        assert str(exc) == f"{signal.Signals(signum).name}: stopped after step 7"
        with pytest.raises(Interrupted, match="received twice"):
            os.kill(os.getpid(), signum)
            for _ in range(1000):
                pass
    assert {s: signal.getsignal(s) for s in before} == before


def test_outside_the_main_thread_the_guard_does_nothing() -> None:
    seen: list[bool] = []

    def work() -> None:
        with StopOnSignal() as stop:
            seen.append(stop.active)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert seen == [False]


def test_an_interrupt_wrapped_in_a_system_error_is_found() -> None:
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("returned a result with an exception set") from ki
    except SystemError as exc:
        found = interrupt_in(exc)
    assert isinstance(found, KeyboardInterrupt)
    assert interrupt_in(ValueError("x")) is None
    loop = RuntimeError("a")
    loop.__context__ = RuntimeError("b")
    loop.__context__.__context__ = loop  # a cycle ends the search
    assert interrupt_in(loop) is None
