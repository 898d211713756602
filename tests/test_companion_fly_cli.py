"""`companion fly` as a real subprocess: against the scripted vehicle (signals, JSON, bad
input) and closed-loop against `sitl serve --lockstep` on both output paths."""

import json
import os
import re
import signal
import subprocess
import sys

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))

from companion_fakes import (
    FAKE_CONTROLLER,
    SHORT_FLIGHT,
    ArduCopterFake,
    FakeVehicle,
    fly_subprocess,
)
from waiting import wait_for

from companion.link import Link, mavlink
from companion.rate_params import PX4_DEFAULT_GAINS, parse_parameter_file
from companion.vehicle import default_nominal_path, default_truth_path, load_vehicle


def test_sigint_in_flight_lands_and_disarms_before_exiting(tmp_path):
    with FakeVehicle() as fake:
        proc = fly_subprocess(
            "--connect", fake.url, "--controller", FAKE_CONTROLLER, "--output", "attitude",
            "--duration", "20", "--json", "--log", str(tmp_path / "f"),
        )  # fmt: skip
        try:
            wait_for(lambda: fake.t_s >= 4.0 or proc.poll() is not None, wait_s=30.0)
            assert fake.record.max_altitude_m > 0.5, "never took off"
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
        rec = fake.record
    assert proc.returncode == 130, err
    assert "interrupted: landing and disarming" in err
    assert rec.disarmed_at_s is not None and rec.altitude_at_disarm_m < 0.02
    assert rec.command_ids()[-1] == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    result = json.loads(out)
    assert result["failsafes"][0]["kind"] == "interrupted"
    assert (tmp_path / "f.csv").stat().st_size > 0 and (tmp_path / "f.tlog").stat().st_size > 0


def test_json_has_the_agreed_keys_and_no_truth(tmp_path):
    with FakeVehicle() as fake:
        proc = fly_subprocess(
            "--connect", fake.url, "--controller", FAKE_CONTROLLER, "--output", "attitude",
            "--json", *SHORT_FLIGHT,
        )  # fmt: skip
        out, err = proc.communicate(timeout=60)
        assert fake.record.param_sets == []  # no parameter is set unless asked
    assert proc.returncode == 0, err
    result = json.loads(out)
    assert "rate_params_applied" not in result
    for key in (
        "rms_position_error_m", "max_position_error_m", "sim_s", "wall_s", "identified",
        "truth", "identification_error_pct", "saturation_fraction", "saturation_s", "overruns",
        "failsafes",
    ):  # fmt: skip
        assert key in result
    assert result["truth"] is None and result["identification_error_pct"] is None
    assert len(result["identified"]["inertia_kg_m2"]) == 3
    assert result["rms_position_error_m"] < 0.01
    assert result["sim_s"] > 5 and result["wall_s"] > 0


def test_a_bad_vehicle_file_is_one_clear_line(tmp_path):
    bad = tmp_path / "v.toml"
    text = default_nominal_path().read_text()
    bad.write_text(re.sub(r"(?m)^mass_kg = .*$", "mass_kg = -1.0", text, count=1))
    proc = fly_subprocess("--nominal", str(bad), "--connect", "udpin:127.0.0.1:0")
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 1
    assert "body.mass_kg" in err and "Traceback" not in err


def test_an_unknown_controller_is_refused():
    proc = fly_subprocess("--controller", "no_such_module:thing", "--connect", "udpin:127.0.0.1:0")
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 1 and "no_such_module" in err


def test_no_vehicle_aborts_after_the_wait():
    proc = fly_subprocess("--connect", "udpin:127.0.0.1:0", "--wait", "0.5", "--json")
    out, _err = proc.communicate(timeout=30)
    assert proc.returncode == 3
    assert json.loads(out)["failsafes"][0]["kind"] == "no vehicle"


def test_an_ardupilot_vehicle_refuses_the_default_motor_output_in_one_clear_line():
    with ArduCopterFake() as fake:
        proc = fly_subprocess("--connect", fake.url, "--json", "--wait", "5")
        out, err = proc.communicate(timeout=30)
        rec = fake.record
    assert proc.returncode == 3, err
    assert "use --output attitude" in err and "Traceback" not in err
    result = json.loads(out)
    assert result["autopilot"] == "ardupilot"
    assert result["failsafes"][0]["kind"] == "unsupported output"
    assert rec.commands == [] and rec.armed_at_s is None


def test_an_unknown_autopilot_is_a_usage_error():
    proc = fly_subprocess("--autopilot", "betaflight", "--connect", "udpin:127.0.0.1:0")
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "--autopilot" in err


# ----- closed loop against the SITL --------------------------------------------------------


def _sitl_flight(output: str, *extra: str) -> dict:
    link = Link("udpin:127.0.0.1:0")
    port = link.local_port
    link.close()
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "serve", "--lockstep", "--seed", "3",
         "--mavlink", f"udpout:127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        proc = fly_subprocess(
            "--connect", f"udpin:127.0.0.1:{port}", "--lockstep", "--output", output,
            "--param-error", "0.3", "--duration", "9.1", "--json", *extra,
        )  # fmt: skip
        out, err = proc.communicate(timeout=120)
    finally:
        sitl.terminate()
        sitl.wait(timeout=10)
    assert proc.returncode == 0, err
    return json.loads(out)


@pytest.mark.slow
def test_adaptive_inverse_dynamics_flies_the_eight_on_the_motor_path():
    result = _sitl_flight("motors")
    assert result["outcome"] == "landed and disarmed"
    # The belief starts 30 % heavy; identification during the climb means the eight
    # starts on identified parameters.
    assert result["rms_position_error_m"] < 0.015
    assert result["max_position_error_m"] < 0.05
    assert abs(result["identified"]["mass_kg"] - 0.7) / 0.7 < 0.01
    truth = np.diag(load_vehicle(default_truth_path()).inertia_kg_m2)
    identified = np.diag(np.array(result["identified"]["inertia_kg_m2"]))
    np.testing.assert_allclose(identified, truth, rtol=0.01)
    assert result["overruns"] <= 2


@pytest.mark.slow
def test_attitude_path_identifies_the_whole_body_and_sets_the_rate_gains_on_the_sitl(tmp_path):
    params = tmp_path / "rates.params"
    result = _sitl_flight("attitude", "--write-rate-params", str(params), "--apply-rate-params")
    assert result["outcome"] == "landed and disarmed"
    assert result["rms_position_error_m"] < 0.03
    assert abs(result["identified"]["mass_kg"] - 0.7) / 0.7 < 0.01
    # the inertia, 30 % wrong at the start, from the SITL's ACTUATOR_OUTPUT_STATUS
    outputs = result["motor_outputs"]
    assert outputs["used"] and outputs["message"] == "ACTUATOR_OUTPUT_STATUS"
    assert outputs["rate_hz"] == pytest.approx(250.0, rel=0.01)
    truth = np.diag(load_vehicle(default_truth_path()).inertia_kg_m2)
    identified = np.diag(np.array(result["identified"]["inertia_kg_m2"]))
    np.testing.assert_allclose(identified, truth, rtol=0.01)
    # the PX4 rate gains for it, scaled from the belief flown (30 % heavy): about 1/1.3
    assert result["rate_params"]["written"]
    gains = parse_parameter_file(params.read_text())
    ratio = gains["MC_ROLLRATE_P"] / PX4_DEFAULT_GAINS["MC_ROLLRATE_P"]
    believed = result["nominal"]["inertia_kg_m2"][0][0]
    assert ratio == pytest.approx(identified[0] / believed, rel=1e-5)
    assert ratio == pytest.approx(1.0 / 1.3, rel=0.03)
    # and set on the SITL after it disarmed, each read back from its PARAM_VALUE as PX4's
    applied = result["rate_params_applied"]
    assert applied["error"] is None
    assert applied["applied"] == pytest.approx(gains, rel=1e-5)  # the file has 6 digits
    assert list(applied["applied"]) == list(PX4_DEFAULT_GAINS)


@pytest.mark.slow
def test_a_short_aggressive_eight_on_the_attitude_path_flies_without_a_false_failsafe():
    # a 1 m eight in 2 s (peak acceleration 10.5 m/s^2, within the thrust): the SITL's mixer
    # saturates and its ATTITUDE_TARGET reports an achieved thrust 0.07 from the one sent
    # with the sent attitude exactly; that was judged someone else's setpoint
    result = _sitl_flight("attitude", "--duration", "2.5", "--size", "1", "--period", "2")
    assert result["outcome"] == "landed and disarmed" and result["failsafes"] == []
    link = result["link"]
    assert link["echoes_exact"] >= 0.99 * link["echoes_judged"] > 0
    assert result["max_position_error_m"] < 0.5


@pytest.mark.slow
def test_attitude_path_identifies_the_whole_body_from_pwm_at_50_hz():
    # one mixer cycle in five: the periods between are reconstructed from the rate loop's
    # inputs (companion.motor_outputs.InterSampleFit); PWM is then preferred to ESC_STATUS
    result = _sitl_flight("attitude", "--motor-output-rate", "50")
    assert result["outcome"] == "landed and disarmed"
    outputs = result["motor_outputs"]
    assert outputs["used"] and outputs["message"] == "ACTUATOR_OUTPUT_STATUS"
    assert outputs["rate_hz"] == pytest.approx(50.0, rel=0.01)
    # the 50 Hz targets (the flight gives 0.06-0.09 %, the same whatever the load:
    # lock-step, docs/sitl.md); the mass-only path leaves every moment 30 %
    truth = load_vehicle(default_truth_path()).inertia_kg_m2
    identified = np.array(result["identified"]["inertia_kg_m2"])
    np.testing.assert_allclose(np.diag(identified), np.diag(truth), rtol=0.02)
    assert np.linalg.norm(identified - truth) < 0.05 * np.linalg.norm(truth)
    assert result["overruns"] == 0 and result["missed_ticks"] == 0


@pytest.mark.slow
def test_attitude_path_identifies_the_whole_body_from_the_rotor_speeds_when_asked():
    # --motor-outputs rpm: ESC_STATUS alone is asked for (at 50 Hz, a serial ESC telemetry's
    # pace) and flown on, although the SITL would send PWM as well
    result = _sitl_flight("attitude", "--motor-outputs", "rpm", "--motor-output-rate", "50")
    assert result["outcome"] == "landed and disarmed"
    outputs = result["motor_outputs"]
    assert outputs["source"] == "rpm" and list(outputs["rates_hz"]) == ["ESC_STATUS"]
    assert outputs["used"] and outputs["message"] == "ESC_STATUS" and outputs["kind"] == "rpm"
    assert outputs["rate_hz"] == pytest.approx(50.0, rel=0.02)
    assert outputs["paired"] > 4000
    # each ESC_STATUS decoded once and counted received (it was counted bad, about 2 266 a
    # flight, and its bytes rescanned)
    assert result["link"]["bad_packets"] == 0
    assert result["link"]["received"] > outputs["reports"]
    truth = load_vehicle(default_truth_path())
    assert abs(result["identified"]["mass_kg"] - truth.mass_kg) < 0.005 * truth.mass_kg
    # the mass-only attitude path leaves every moment 30 % wrong; the 50 Hz targets
    identified = np.array(result["identified"]["inertia_kg_m2"])
    inertia = truth.inertia_kg_m2
    np.testing.assert_allclose(np.diag(identified), np.diag(inertia), rtol=0.02)
    assert np.linalg.norm(identified - inertia) < 0.05 * np.linalg.norm(inertia)


def test_summary_says_what_the_attitude_path_identified_from():
    from companion.fly_cli import summary_lines

    base = {"outcome": "landed and disarmed", "overruns": 0}
    used = {"used": True, "message": "ESC_STATUS", "rate_hz": 50.2, "kind": "rpm", "paired": 7}
    lines = summary_lines({**base, "motor_outputs": used})
    assert "motor outputs: ESC_STATUS at 50 Hz (rpm), 7 periods identified from" in lines
    lines = summary_lines({**base, "motor_outputs": {"used": False, "rates_hz": {}}})
    assert "motor outputs: none usable, the mass only identified" in lines
    assert not any(x.startswith("motor outputs") for x in summary_lines(base))


def test_flight_options_are_the_fly_defaults_with_the_given_ones_and_refuse_a_misspelling():
    from companion.fly_cli import flight_options

    options = flight_options(duration=5.0, output="attitude")
    assert (options.duration, options.output) == (5.0, "attitude")
    assert options.autopilot == "auto" and options.motor_output_rate == 250.0
    assert options.signing_key is None and not options.apply_rate_params
    with pytest.raises(TypeError, match="not options of companion fly: durration"):
        flight_options(durration=5.0)
