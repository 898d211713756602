"""companion.runtime.pacing: which states a (lock-step) loop acts on, and when a setpoint
may go out for want of a state."""

import numpy as np
import pytest

from companion.runtime.pacing import UNSTEPPED, may_kick, stepped_states
from companion.runtime.phase import Phase
from companion.state import VehicleState

STATE = VehicleState(0.004, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
STREAMING = [p for p in Phase if p not in UNSTEPPED]


@pytest.mark.parametrize("phase", sorted(UNSTEPPED, key=lambda p: p.value))
def test_before_the_stream_a_lockstep_loop_takes_no_state_but_acts_on_the_answers(phase):
    assert stepped_states([STATE], phase, lockstep=True) == ([], True)
    assert not may_kick(True, phase, sent_any=False, have_state=False)
    assert not may_kick(True, phase, sent_any=True, have_state=True)


@pytest.mark.parametrize("phase", STREAMING)
def test_in_the_stream_a_lockstep_loop_acts_only_with_the_state_of_a_step(phase):
    assert stepped_states([STATE], phase, lockstep=True) == ([STATE], True)
    assert stepped_states([], phase, lockstep=True) == ([], False)
    # the stream's first setpoint, stamped before any state, is not sent again
    assert may_kick(True, phase, sent_any=False, have_state=False)
    assert not may_kick(True, phase, sent_any=True, have_state=False)
    assert may_kick(True, phase, sent_any=True, have_state=True)


@pytest.mark.parametrize("phase", list(Phase))
def test_a_free_running_loop_acts_on_everything_and_may_always_kick(phase):
    assert stepped_states([STATE], phase, lockstep=False) == ([STATE], True)
    assert stepped_states([], phase, lockstep=False) == ([], True)
    assert may_kick(False, phase, sent_any=True, have_state=False)
