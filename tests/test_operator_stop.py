"""groundstation.operator_stop: the first Ctrl-C is a request checked between cycles, the second forces."""

from __future__ import annotations

import os
import signal

import pytest

from groundstation.operator_stop import OperatorStop


def test_first_sigint_sets_the_flag_second_raises_and_the_handler_is_restored() -> None:
    before = signal.getsignal(signal.SIGINT)
    with OperatorStop() as stop:
        assert not stop.requested
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.requested                         # no exception: the loop finishes its cycle
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is before


def test_outside_the_main_thread_it_is_inert() -> None:
    import threading

    seen: list[bool] = []

    def body() -> None:
        with OperatorStop() as stop:
            seen.append(stop.requested)

    t = threading.Thread(target=body)
    t.start()
    t.join()
    assert seen == [False]
