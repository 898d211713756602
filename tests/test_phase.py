"""companion.runtime.phase: the phases of a flight and the transitions the machine has."""

import pytest

from companion.errors import CompanionError
from companion.runtime.phase import AIRBORNE, TRANSITIONS, Phase, PhaseTransitionError, transition

NOMINAL_FLIGHT = (
    Phase.CONFIGURE, Phase.PRESTREAM, Phase.OFFBOARD, Phase.ARMING, Phase.TAKEOFF,
    Phase.TRAJECTORY, Phase.LANDING, Phase.DISARMING, Phase.DONE,
)  # fmt: skip


def test_a_nominal_flight_goes_through_the_table_from_configure_to_done():
    phase = Phase.CONFIGURE
    for to in NOMINAL_FLIGHT[1:]:
        phase = transition(phase, to)
        assert phase is to


def test_ardupilot_reads_its_parameters_before_configuring():
    assert transition(transition(Phase.CONFIGURE, Phase.PREFLIGHT), Phase.CONFIGURE) is (
        Phase.CONFIGURE
    )


@pytest.mark.parametrize("phase", list(Phase))
def test_every_phase_can_finish(phase):
    assert transition(phase, Phase.DONE) is Phase.DONE


def test_a_transition_the_table_does_not_have_is_a_typed_error():
    with pytest.raises(PhaseTransitionError, match="prestream to takeoff"):
        transition(Phase.PRESTREAM, Phase.TAKEOFF)
    with pytest.raises(CompanionError):
        transition(Phase.DONE, Phase.CONFIGURE)  # a finished flight stays finished
    with pytest.raises(PhaseTransitionError):
        transition(Phase.DISARMING, Phase.TAKEOFF)  # no take-off again after touch-down


def test_only_airborne_phases_hold_or_land_and_every_phase_has_a_row():
    assert set(TRANSITIONS) == set(Phase)
    for phase, targets in TRANSITIONS.items():
        if Phase.LANDING in targets or Phase.HOLD in targets:
            assert phase in AIRBORNE
