"""The flight controller's land detector: in the air on a climb, landed after being still
with low thrust for LAND_DETECT_TIME_S, and the ground remembered."""

from sitl.fc import LAND_DETECT_TIME_S, LandDetector, LandedState

HOVER = 0.5
STILL = [0.0, 0.0, 0.0]


def test_a_climb_away_from_the_ground_is_in_the_air():
    det = LandDetector()
    assert not det.update(0.0, [0.0, 0.0, 0.0], STILL, True, HOVER, lambda: HOVER)
    assert det.state == LandedState.ON_GROUND and not det.flew
    det.update(0.1, [0.0, 0.0, 0.2], [0.0, 0.0, 0.1], True, HOVER, lambda: HOVER)
    assert det.state == LandedState.IN_AIR and det.flew


def test_still_with_low_thrust_for_the_detection_time_is_a_landing_at_that_height():
    det = LandDetector()
    det.update(0.0, [0.0, 0.0, 1.0], [0.0, 0.0, 0.5], True, HOVER, lambda: HOVER)
    low = 0.3 * HOVER
    assert not det.update(1.0, [0.0, 0.0, 0.05], STILL, True, HOVER, lambda: low)
    assert not det.update(
        1.0 + 0.5 * LAND_DETECT_TIME_S, [0, 0, 0.05], STILL, True, HOVER, lambda: low
    )
    # hover thrust: not landed, and the wait starts again
    assert not det.update(1.4, [0.0, 0.0, 0.05], STILL, True, HOVER, lambda: HOVER)
    assert not det.update(1.5, [0.0, 0.0, 0.05], STILL, True, HOVER, lambda: low)
    assert det.state == LandedState.IN_AIR
    assert det.update(1.5 + LAND_DETECT_TIME_S, [0, 0, 0.05], STILL, True, HOVER, lambda: low)
    assert det.state == LandedState.ON_GROUND
    assert det.landed_at == 1.5 + LAND_DETECT_TIME_S and det.ground_z == 0.05


def test_disarmed_it_rests_on_the_lowest_ground_seen_since_it_flew():
    det = LandDetector()
    det.update(0.0, [0.0, 0.0, 0.3], STILL, False, HOVER, lambda: 0.0)
    assert det.ground_z == 0.3  # never flew: wherever it stands
    det.update(0.1, [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], True, HOVER, lambda: HOVER)
    det.update(5.0, [0.0, 0.0, 0.1], STILL, False, HOVER, lambda: 0.0)
    assert det.state == LandedState.ON_GROUND and det.ground_z == 0.1
