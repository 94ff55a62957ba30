"""A stop signal lands between two search steps, never half-way through one."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from companion.config import MissionConfig
from companion.executive.executive import MissionExecutive
from companion.strategies import PaperSearch
from harness.runner import SimBackend
from sim_vehicle.world import World


class _SignalledMidStep(PaperSearch):
    """The paper search, sent SIGINT while its third step is being computed."""

    def step(self, inp):
        if inp.step == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return super().step(inp)


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="no signal masks here")
def test_a_stop_signal_waits_for_the_step_to_finish():
    cfg = MissionConfig()
    searcher = _SignalledMidStep(cfg)
    empty = World(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    ex = MissionExecutive(searcher, SimBackend(cfg, empty, seed=0), max_steps=100,
                          hold_signals=True)
    with pytest.raises(KeyboardInterrupt):
        ex.run()
    # the interrupted step ran to its end and was counted: searcher and record agree
    assert ex.record.steps == 3
    assert len(ex.record.records) == 3 and searcher.maps.status.seen.any()


class _SignalledBetweenSteps(SimBackend):
    """A simulated vehicle whose third observation is waited for when SIGINT comes."""

    calls = 0

    def next_observation(self, stale_after):
        self.calls += 1
        if self.calls == 3:
            os.kill(os.getpid(), signal.SIGINT)
        return super().next_observation(stale_after)


def test_a_stop_signal_between_steps_goes_on_at_once_and_the_handlers_are_put_back():
    cfg = MissionConfig()
    empty = World(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    ex = MissionExecutive(PaperSearch(cfg), _SignalledBetweenSteps(cfg, empty, seed=0),
                          max_steps=100, hold_signals=True)
    with pytest.raises(KeyboardInterrupt):
        ex.run()
    assert ex.record.steps == 2  # the third step was not begun
    assert {s: signal.getsignal(s) for s in before} == before
    done = MissionExecutive(PaperSearch(cfg), SimBackend(cfg, empty, seed=0), max_steps=3,
                            hold_signals=True)
    assert done.run().steps == 3
    assert {s: signal.getsignal(s) for s in before} == before
