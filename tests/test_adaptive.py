"""Adaptive controllers: identification on the applied command, adoption, re-design."""

import numpy as np
import pytest
from rigid_body import WRENCH_GIVEN, rigid_body_samples, rotorless

from companion.adaptive import AdaptiveController
from companion.controllers import make_controller
from companion.state import VehicleState
from companion.trajectory import Hover
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())


def _hover_run(ctrl, true_mass_kg, seconds=20.0, rate_hz=100.0):
    """Feed a vertical-only point mass (level attitude) flown by ``ctrl``'s own thrust."""
    g = NOMINAL.gravity_m_s2
    ref = Hover((0.0, 0.0, 1.0)).sample(0.0)
    z, vz = 1.0, 0.0
    dt = 1.0 / rate_hz
    rng = np.random.default_rng(0)
    for k in range(round(seconds * rate_hz)):
        st = VehicleState(
            k * dt, np.array([0, 0, z]), np.array([0, 0, vz]), np.zeros(3), np.zeros(3)
        )
        out = ctrl.update(st, ref)
        # gusty vertical disturbance so that the thrust varies
        acc = out.thrust_n / true_mass_kg - g + 0.5 * rng.normal()
        vz += acc * dt
        z += vz * dt
    return z


def test_adaptive_inverse_dynamics_finds_the_mass_and_flies_on_it():
    wrong = NOMINAL.with_param_error(0.4)
    ctrl = make_controller("inverse-dynamics", wrong, adaptive=True, mass_only=True)
    assert isinstance(ctrl, AdaptiveController)
    z = _hover_run(ctrl, NOMINAL.mass_kg)
    est = ctrl.estimate()
    assert abs(est.mass_kg - NOMINAL.mass_kg) / NOMINAL.mass_kg < 0.01
    assert abs(z - 1.0) < 0.05
    assert est.healthy and est.covariance.shape == (7, 7)
    # mass only: the inertia belief is untouched
    assert np.allclose(est.inertia_kg_m2, wrong.inertia_kg_m2)


def test_adaptive_state_feedback_redesigns_its_gains_when_the_mass_changes():
    wrong = NOMINAL.with_param_error(-0.3)
    ctrl = make_controller("state-feedback", wrong, adaptive=True, mass_only=True)
    k0 = ctrl.inner.K.copy()
    _hover_run(ctrl, NOMINAL.mass_kg)
    assert ctrl.redesigns >= 1
    assert not np.allclose(ctrl.inner.K, k0)
    assert abs(ctrl.estimate().mass_kg - NOMINAL.mass_kg) / NOMINAL.mass_kg < 0.01


def test_non_adaptive_controller_keeps_its_belief():
    wrong = NOMINAL.with_param_error(0.4)
    ctrl = make_controller("inverse-dynamics", wrong, adaptive=False)
    _hover_run(ctrl, NOMINAL.mass_kg, seconds=2.0)
    assert ctrl.estimate().mass_kg == wrong.mass_kg
    assert ctrl.estimate().covariance is None


def test_adaptive_law_on_shared_kinematics_commands_what_it_commands_on_its_own():
    wrong = NOMINAL.with_param_error(0.3)
    shared = make_controller("inverse-dynamics", wrong, adaptive=True)
    alone = make_controller("inverse-dynamics", wrong, adaptive=True)
    assert shared._shares_kinematics
    alone._shares_kinematics = False  # the law computes the state's kinematics itself
    _hover_run(shared, NOMINAL.mass_kg, seconds=3.0)
    _hover_run(alone, NOMINAL.mass_kg, seconds=3.0)
    ref = Hover((0.0, 0.0, 1.0)).sample(3.0)
    st = VehicleState(3.0, np.array([0.1, -0.1, 0.9]), np.array([0.2, 0.1, -0.1]),
                      np.array([0.05, -0.04, 0.3]), np.array([0.1, 0.2, -0.1]))  # fmt: skip
    a, b = shared.update(st, ref), alone.update(st, ref)
    assert shared.identifier.iterations == alone.identifier.iterations >= 1
    assert np.array_equal(a.motor_thrust_n, b.motor_thrust_n)
    assert np.array_equal(a.attitude_target_nwu_flu, b.attitude_target_nwu_flu)
    assert shared.estimate().mass_kg == alone.estimate().mass_kg


def test_identifier_freezes_on_an_infinite_angle_without_a_crash_of_its_own():
    ctrl = make_controller("inverse-dynamics", NOMINAL, adaptive=True)
    ref = Hover((0.0, 0.0, 1.0)).sample(0.0)
    level = VehicleState(0.0, np.array([0, 0, 1.0]), np.zeros(3), np.zeros(3), np.zeros(3))
    ctrl.update(level, ref)
    bad = VehicleState(0.004, np.array([0, 0, 1.0]), np.zeros(3),
                       np.array([np.inf, 0.0, 0.0]), np.zeros(3))  # fmt: skip
    ident = ctrl.identifier
    assert not ident.update(bad, np.zeros(3), 10.0, [400.0] * 4)
    assert not ident.healthy and ident.reason == "non-finite state"


def _roll_pitch_torque_n_m(t_s):
    """Roll and pitch excited, no yaw torque (a hover's position holding)."""
    return 0.02 * np.array([np.sin(2.1 * t_s), np.sin(1.3 * t_s + 1), 0.0])


def test_roll_pitch_inertia_is_adopted_before_a_yaw_identifies_iz():
    # principal axes along the body's and Ix = Iy: no torque about z, no yaw motion
    # (Iz dr = (Ix - Iy) p q = 0), nothing says Iz
    ix, _, iz = np.diag(NOMINAL.inertia_kg_m2)
    truth = rotorless(NOMINAL).with_body(NOMINAL.mass_kg, np.diag([ix, ix, iz]))
    wrong = truth.with_param_error(0.5)
    ctrl = AdaptiveController(
        make_controller("state-feedback", wrong, adaptive=False), wrong, WRENCH_GIVEN,
        applied_input=True,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    samples = rigid_body_samples(truth, 3.0, _roll_pitch_torque_n_m, gyro_noise_rad_s=1e-3, rng=rng)
    for state, torque, thrust in samples:
        ctrl.observe(state, torque, thrust, [0.0] * 4)
    belief, true_i = ctrl.estimate().inertia_kg_m2, truth.inertia_kg_m2
    # the roll-pitch block is flown on what it identified (within 2 % of the moments'
    # scale; the belief was 50 % heavy); Iz waits for a yaw
    scale = np.trace(true_i) / 3.0
    for r, c in ((0, 0), (0, 1), (1, 1)):
        assert belief[r, c] == pytest.approx(true_i[r, c], abs=0.02 * scale)
    assert belief[2, 2] == wrong.inertia_kg_m2[2, 2]
    assert ctrl.identifier.relative_std()[5] > ctrl.adopt_relative_std


def _eight_with_late_answers(told: bool, late_fraction: float, seed: int = 3) -> dict:
    """8 s of a figure-eight of the SITL's plant (paper truth) on an adaptive law whose belief
    is 30 % heavy, where at a ``late_fraction`` of the cycles (seeded) the vehicle flies the
    command it flew before instead of our answer, as a real-time vehicle does when an answer
    arrives after its cycle; ``told``: the law is told so (:meth:`AdaptiveController.flew`).
    Returns the identification errors, percent."""
    from companion import frames
    from companion.control import MotorCommandMap
    from companion.evaluation import identification_errors_pct
    from companion.trajectory import FigureEight
    from companion.vehicle import default_truth_path
    from sitl.sensors import SensorConfig
    from sitl.simulation import Simulation

    truth = load_vehicle(default_truth_path())
    traj = FigureEight(size_m=1.0, period_s=4.0, altitude_m=1.5, ramp_s=0.5)
    ref0 = traj.sample(0.0)
    sim = Simulation(truth, sensor_config=SensorConfig.ideal(), seed=seed, start_airborne=True,
                     start_pos_nwu_m=tuple(ref0.pos_nwu_m), start_yaw_rad=ref0.yaw_rad)  # fmt: skip
    plant, sensors = sim.plant, sim.sensors
    ctrl = make_controller("inverse-dynamics", NOMINAL.with_param_error(0.3), True)
    commands = MotorCommandMap(NOMINAL.with_param_error(0.3)).commands
    rng = np.random.default_rng(seed)
    dt = 1.0 / 250.0
    flying = answer = None
    for k in range(2000):
        inputs = plant.measurement_inputs()
        m = sensors.measure_plant_flat(plant, inputs[0]).flat
        euler = frames.euler_from_unit_quat(*m[12:16])
        state = VehicleState(k * dt, np.array(m[6:9]), np.array(m[9:12]), np.array(euler),
                             np.array(m[0:3]))  # fmt: skip
        if told and flying is not None and flying[0] < answer[0]:
            assert ctrl.flew(flying[0])
        out = ctrl.update(state, traj.sample(k * dt))
        answer = (k * dt, commands(out.floats[3:7]))
        if flying is None or rng.random() >= late_fraction:
            flying = answer
        plant.advance(dt, np.array(flying[1]), True)
    est = ctrl.identified()
    return identification_errors_pct(
        est.mass_kg, est.inertia_kg_m2, truth.mass_kg, truth.inertia_kg_m2
    )


@pytest.mark.slow
def test_periods_flown_on_an_older_command_are_identified_with_it_once_told():
    on_time = _eight_with_late_answers(told=False, late_fraction=0.0)
    untold = _eight_with_late_answers(told=False, late_fraction=0.15)
    told = _eight_with_late_answers(told=True, late_fraction=0.15)
    # paired with the command it did not fly, one period in seven biases the inertia
    assert untold["tensor_norm"] > 1.0
    # told, the late periods cost nothing: as accurate as a vehicle that is never late
    assert told["tensor_norm"] < 0.1 and told["principal_max"] < 0.1
    assert abs(told["tensor_norm"] - on_time["tensor_norm"]) < 0.05


def test_an_output_the_law_no_longer_remembers_cannot_be_named_as_flown():
    ctrl = make_controller("inverse-dynamics", NOMINAL, True)
    ref = Hover((0.0, 0.0, 1.0)).sample(0.0)
    for k in range(12):
        st = VehicleState(k * 0.004, np.array([0, 0, 1.0]), np.zeros(3), np.zeros(3), np.zeros(3))
        ctrl.update(st, ref)
    assert ctrl.flew(11 * 0.004) and ctrl.flew(4 * 0.004)
    assert not ctrl.flew(3 * 0.004)  # older than the last OUTPUTS_KEPT (8)
    assert not ctrl.flew(0.5)
