"""In-process harness: seeded closed-loop flights assert tracking and identification."""

import dataclasses

import numpy as np
import pytest

from companion.takeoff import LIFTOFF_HEIGHT_M
from companion.vehicle import (
    default_nominal_path,
    default_truth_path,
    family_paths,
    load_vehicle,
    save_vehicle,
)
from sitl.harness import FlightConfig, HarnessError, flight_nominal, run_flight

REQUIRED = (
    "rms_position_error_m", "max_position_error_m", "sim_s", "wall_s", "identified", "truth",
    "identification_error_pct", "saturation_fraction", "saturation_s", "overruns",
)  # fmt: skip


def test_perfect_parameters_track_the_eight_within_millimetres():
    s = run_flight(FlightConfig(adaptive=False, duration_s=4.0, seed=1)).summary
    for key in REQUIRED:
        assert key in s
    assert s["rms_position_error_m"] < 0.005
    assert s["saturation_fraction"] == 0.0 and s["overruns"] == 0
    assert s["sim_s"] == pytest.approx(4.0)


def test_adaptive_flight_identifies_mass_from_a_wrong_belief():
    s = run_flight(FlightConfig(adaptive=True, param_error=0.3, duration_s=4.0, seed=2)).summary
    err = s["identification_error_pct"]
    assert err["mass"] < 1.0
    assert err["tensor_norm"] < 30.0  # started 30 % off
    assert s["healthy"]
    assert s["rms_position_error_m"] < 0.1


def test_flights_are_deterministic_for_a_seed():
    cfg = FlightConfig(duration_s=1.0, turbulence="light", seed=5, record=True)
    a, b = run_flight(cfg), run_flight(cfg)
    assert a.summary["rms_position_error_m"] == b.summary["rms_position_error_m"]
    assert np.array_equal(a.series["pos_nwu_m"], b.series["pos_nwu_m"])
    assert a.series["phi"].shape == (250, 7) and a.series["P_diag"].shape == (250, 7)
    c = run_flight(FlightConfig(duration_s=1.0, turbulence="light", seed=6))
    assert c.summary["rms_position_error_m"] != a.summary["rms_position_error_m"]


def test_attitude_path_without_motor_outputs_identifies_the_mass_only():
    cfg = FlightConfig(
        output="attitude", motor_outputs="none", duration_s=3.0, param_error=0.2, seed=3
    )
    s = run_flight(cfg).summary
    assert s["rms_position_error_m"] < 0.1
    assert s["identification_error_pct"]["mass"] < 2.0
    # mass only on this path: the inertia belief stays the nominal's
    assert s["identification_error_pct"]["principal_max"] == pytest.approx(20.0, rel=1e-6)


@pytest.mark.parametrize(("kind", "rate_hz"), [("pwm", 250.0), ("rpm", 50.0)])
def test_attitude_path_identifies_the_inertia_from_late_motor_outputs(kind, rate_hz):
    cfg = FlightConfig(
        output="attitude", motor_outputs=kind, motor_output_rate_hz=rate_hz,
        motor_output_latency_s=0.015, duration_s=5.0, param_error=0.3,
        turbulence="light", seed=3,
    )  # fmt: skip
    s = run_flight(cfg).summary
    assert s["rms_position_error_m"] < 0.05
    assert s["identification_error_pct"]["mass"] < 1.0
    # from 30 % wrong: the moments come from the reported outputs, paired with the states
    assert s["identification_error_pct"]["principal_max"] < 3.0


def test_state_feedback_flies_the_eight():
    s = run_flight(
        FlightConfig(controller="state-feedback", adaptive=False, duration_s=3.0)
    ).summary
    assert s["rms_position_error_m"] < 0.02


def test_a_param_error_making_a_non_physical_body_is_a_clear_error():
    config = FlightConfig(param_error=1.5, param_error_target="Iz")  # the triangle inequality
    with pytest.raises(HarnessError, match="non-physical"):
        flight_nominal(config)


def test_bad_configuration_is_a_clear_error():
    with pytest.raises(HarnessError, match="controller"):
        FlightConfig(controller="pid")
    with pytest.raises(HarnessError, match="turbulence"):
        FlightConfig(turbulence="hurricane")
    with pytest.raises(HarnessError, match="multiple"):
        FlightConfig(physics_rate_hz=1000.0, control_rate_hz=300.0)


def test_recorded_measured_states_replay_the_flight_exactly():
    from companion.controllers import make_controller
    from companion.state import VehicleState
    from sitl.harness import MotorCommandMap, flight_nominal, flight_trajectory

    cfg = FlightConfig(param_error=0.3, duration_s=1.0, turbulence="moderate", seed=4, record=True)
    series = run_flight(cfg).series
    nominal = flight_nominal(cfg)
    traj = flight_trajectory(cfg)
    ctrl = make_controller(cfg.controller, nominal, adaptive=True)
    cmd_map = MotorCommandMap(nominal)
    replayed = []
    for k, t in enumerate(series["t_s"]):
        state = VehicleState(
            float(t), series["meas_pos_nwu_m"][k], series["meas_vel_nwu_m_s"][k],
            series["meas_euler_rad"][k], series["meas_rate_flu_rad_s"][k],
        )  # fmt: skip
        out = ctrl.update(state, traj.sample(float(t)))
        replayed.append(cmd_map.commands(out.motor_thrust_n.tolist()))
    assert np.array_equal(np.array(replayed), series["motor_command"])
    assert ctrl.identifier.healthy and ctrl.identifier.iterations >= 1
    # the measurement is noisy but close to the truth
    assert np.max(np.abs(series["meas_pos_nwu_m"] - series["pos_nwu_m"])) < 0.1


def test_takeoff_start_climbs_from_the_ground_and_judges_the_eight_only():
    cfg = FlightConfig(start="takeoff", param_error=-0.4, duration_s=2.0, seed=3, record=True)
    result = run_flight(cfg)
    s, series = result.summary, result.series
    assert s["takeoff_s"] > 2.0
    assert s["sim_s"] == pytest.approx(s["takeoff_s"] + 2.0)
    t = series["t_s"]
    assert t[0] == pytest.approx(-s["takeoff_s"])
    assert series["pos_nwu_m"][0, 2] == pytest.approx(0.0, abs=1e-6)
    # the identifier's rows start in the climb, clear of the ground (the floors count from it)
    start, mass_start = s["identification_start_s"], s["mass_rows_start_s"]
    assert -s["takeoff_s"] < start < mass_start < 0.0
    assert series["pos_nwu_m"][t >= start][0, 2] > LIFTOFF_HEIGHT_M
    # a belief 40 % light leaves the ground late, far below the climb's reference; the error
    # over the eight after the identified climb is millimetres
    climb_err = np.linalg.norm(series["pos_nwu_m"] - series["ref_pos_nwu_m"], axis=1)[t < 0]
    assert climb_err.max() > 0.1
    assert s["rms_position_error_m"] < 0.005
    assert s["identification_error_pct"]["mass"] < 0.5


def test_adaptive_takeoff_from_a_wrong_belief_tracks_as_well_as_perfect_parameters():
    def rms(error):
        cfg = FlightConfig(start="takeoff", param_error=error, duration_s=6.0, seed=3)
        return run_flight(cfg).summary["rms_position_error_m"]

    perfect = rms(0.0)
    for error in (-0.4, 0.8):
        assert rms(error) <= 1.25 * perfect


def test_attitude_path_takes_off_through_the_sitl_arming_and_offboard():
    cfg = FlightConfig(output="attitude", start="takeoff", param_error=0.3, duration_s=2.0, seed=3)
    s = run_flight(cfg).summary
    assert s["rms_position_error_m"] < 0.02
    assert s["identification_error_pct"]["mass"] < 1.0


def test_unknown_start_is_a_clear_error():
    with pytest.raises(HarnessError, match="start"):
        FlightConfig(start="catapult")


def test_heavy_rotors_with_a_propellers_yaw_ratio_saturate_yaw_and_stay_safe(tmp_path):
    # the paper's vehicle with a 10-inch propeller's k1/k2 (0.016 m) but its 1e-3 kg m^2
    # rotors: the rotors' reaction torque is more than the weak yaw can answer
    paths = []
    for name, source in (("truth", default_truth_path()), ("nominal", default_nominal_path())):
        vehicle = load_vehicle(source)
        heavy = dataclasses.replace(vehicle, k1_n_m_s2=0.016 * vehicle.k2_n_s2)
        paths.append(tmp_path / f"heavy_{name}.toml")
        save_vehicle(heavy, paths[-1])
    s = run_flight(
        FlightConfig(truth_path=str(paths[0]), nominal_path=str(paths[1]), duration_s=8.0, seed=3)
    ).summary
    assert s["saturation_s"]["yaw"] > 4.0
    assert s["saturation_s"]["thrust"] == 0.0
    assert s["rms_position_error_m"] < 0.3 and s["max_position_error_m"] < 0.5


def test_a_family_member_flies_the_eight_without_saturating():
    truth, nominal = family_paths("x450")
    s = run_flight(
        FlightConfig(truth_path=str(truth), nominal_path=str(nominal), duration_s=8.0, seed=3)
    ).summary
    assert sum(s["saturation_s"].values()) == 0.0
    assert s["rms_position_error_m"] < 0.03
