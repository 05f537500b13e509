"""A SIGINT inside ``uninterrupted()`` is raised when the block ends, never in its middle."""

from __future__ import annotations

import os
import signal

import pytest

from roomba_sim.interrupts import deferring_sigint, uninterrupted


@pytest.fixture
def deferring_handler():
    previous = signal.signal(signal.SIGINT, deferring_sigint)
    yield
    signal.signal(signal.SIGINT, previous)


def test_sigint_inside_the_block_is_raised_at_its_end(deferring_handler):
    done = []
    with pytest.raises(KeyboardInterrupt):
        with uninterrupted():
            os.kill(os.getpid(), signal.SIGINT)
            for step in range(1000):         # the handler has run by now (bytecode checks)
                done.append(step)
            with uninterrupted():            # nested: still deferred to the outermost end
                done.append("nested")
            done.append("end")
    assert done[-2:] == ["nested", "end"] and len(done) == 1002
    with uninterrupted():                    # nothing left pending
        pass


def test_sigint_outside_a_block_is_raised_at_once(deferring_handler):
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(10**6):
            pass
        raise AssertionError("KeyboardInterrupt was not raised at once")
