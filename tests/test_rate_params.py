"""Rate-loop gains scaled to the identified inertia, and their parameter files."""

import pytest

from companion.rate_params import (
    ARDUPILOT_DEFAULT_GAINS,
    PX4_DEFAULT_GAINS,
    RateParamsError,
    axis_of,
    format_mission_planner_parm,
    format_qgc_params,
    parameter_file_text,
    parse_parameter_file,
    scaled_rate_gains,
)

TUNED = (0.01, 0.02, 0.03)


def test_each_axis_gains_scale_with_its_inertia_ratio():
    gains = scaled_rate_gains("px4", (0.005, 0.02, 0.06), TUNED)
    assert gains["MC_ROLLRATE_P"] == pytest.approx(0.5 * PX4_DEFAULT_GAINS["MC_ROLLRATE_P"])
    assert gains["MC_ROLLRATE_D"] == pytest.approx(0.5 * PX4_DEFAULT_GAINS["MC_ROLLRATE_D"])
    assert gains["MC_PITCHRATE_I"] == pytest.approx(PX4_DEFAULT_GAINS["MC_PITCHRATE_I"])
    assert gains["MC_YAWRATE_P"] == pytest.approx(2.0 * PX4_DEFAULT_GAINS["MC_YAWRATE_P"])
    ardu = scaled_rate_gains("ardupilot", (0.013, 0.02, 0.03), TUNED, {"ATC_RAT_RLL_P": 0.2})
    assert ardu["ATC_RAT_RLL_P"] == pytest.approx(0.26)
    assert ardu["ATC_RAT_YAW_I"] == pytest.approx(ARDUPILOT_DEFAULT_GAINS["ATC_RAT_YAW_I"])
    assert [axis_of(n) for n in ("ATC_RAT_PIT_D", "MC_YAWRATE_I")] == [1, 2]


def test_implausible_ratios_and_bad_input_are_refused():
    with pytest.raises(RateParamsError, match="roll"):
        scaled_rate_gains("px4", (0.1, 0.02, 0.03), TUNED)
    with pytest.raises(RateParamsError):
        scaled_rate_gains("px4", (0.01, -0.02, 0.03), TUNED)
    with pytest.raises(RateParamsError):
        scaled_rate_gains("inav", TUNED, TUNED)


def test_parameter_files_read_back_what_was_written():
    gains = scaled_rate_gains("px4", (0.012, 0.018, 0.033), TUNED)
    qgc = format_qgc_params(gains)
    assert "1\t1\tMC_ROLLRATE_P\t" in qgc and qgc.splitlines()[0].startswith("#")
    assert parse_parameter_file(qgc) == pytest.approx(gains, rel=1e-5)
    parm = format_mission_planner_parm(scaled_rate_gains("ardupilot", TUNED, TUNED))
    assert "ATC_RAT_YAW_P,0.18\n" in parm
    text = parameter_file_text("ardupilot", scaled_rate_gains("ardupilot", TUNED, TUNED))
    assert parse_parameter_file(text) == pytest.approx(ARDUPILOT_DEFAULT_GAINS)
    with pytest.raises(RateParamsError):
        parameter_file_text("inav", {})
