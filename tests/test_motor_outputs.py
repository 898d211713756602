"""The flight controller's motor outputs as the identifier's applied command."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.identification import IdentifierConfig
from companion.model import allocation_matrix
from companion.motor_outputs import (
    FIT_MIN_REPORTS_PER_INPUT,
    RAD_S_PER_RPM,
    RATE_DOT_TERMS,
    RATE_LOOP_INPUTS,
    InterSampleFit,
    MotorOutputAligner,
    MotorOutputError,
    MotorOutputModel,
    identifier_for_motor_outputs,
    rate_loop_inputs,
)
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
MODEL = MotorOutputModel(NOMINAL)
LO, HI = NOMINAL.omega_min_rad_s, NOMINAL.omega_max_rad_s
# speeds whose thrust every motor's curve covers
CURVE_LO = max(LO, *(math.sqrt(m.curve.thrust_n[0] / NOMINAL.k2_n_s2) for m in NOMINAL.motors))
CURVE_HI = min(HI, *(math.sqrt(m.curve.thrust_n[-1] / NOMINAL.k2_n_s2) for m in NOMINAL.motors))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(CURVE_LO * 1.01, CURVE_HI * 0.99), min_size=4, max_size=4))
def test_pwm_of_a_rotor_speed_through_the_curves_gives_the_speed_back(omega):
    pwm = [
        float(m.curve.pwm_for_thrust_us(NOMINAL.k2_n_s2 * w * w))
        for m, w in zip(NOMINAL.motors, omega, strict=True)
    ]
    assert MODEL.omega_from_pwm(pwm) == pytest.approx(omega, rel=1e-9)


def test_pwm_below_the_curve_settles_at_the_minimum_speed_and_rpm_converts():
    floor = [max(LO, math.sqrt(m.curve.thrust_n[0] / NOMINAL.k2_n_s2)) for m in NOMINAL.motors]
    assert MODEL.omega_from_pwm([0.0] * 4) == pytest.approx(floor)
    assert MODEL.omega_from_rpm([6000, 0, -60, 60]) == pytest.approx(
        [6000 * RAD_S_PER_RPM, 0.0, 60 * RAD_S_PER_RPM, 60 * RAD_S_PER_RPM]
    )
    with pytest.raises(MotorOutputError):
        MODEL.omega_from_pwm([1500.0, math.nan, 1500.0, 1500.0])
    with pytest.raises(MotorOutputError):
        MODEL.omega("dshot", [1, 2, 3, 4])


def test_wrench_is_eq_2_of_the_nominal_file():
    omega = np.array([610.0, 640.0, 600.0, 655.0])
    assert MODEL.wrench(omega.tolist()) == pytest.approx(allocation_matrix(NOMINAL) @ omega**2)


def test_measured_speeds_switch_the_lag_model_off_and_commanded_ones_keep_it():
    base = IdentifierConfig(mass_only=True)
    assert identifier_for_motor_outputs(base, "rpm").command_lag_s == 0.0
    assert identifier_for_motor_outputs(base, "rpm").mass_only is False
    assert not identifier_for_motor_outputs(base, "rpm").identify_thrust_mismatch
    pwm = identifier_for_motor_outputs(base, "pwm")
    assert pwm.command_lag_s is None and pwm.identify_thrust_mismatch and not pwm.mass_only


def _pwm(t_s: float) -> list[float]:
    """A known PWM signal, a different ramp per motor."""
    return [1400.0 + 100.0 * t_s * (i + 1) for i in range(4)]


def test_a_pwm_period_gets_the_output_written_at_its_start_once_the_late_report_comes():
    aligner = MotorOutputAligner(MODEL, "pwm")
    dt = 0.004
    out = []
    for k in range(50):
        t = k * dt
        aligner.add_state(t, f"state {k}")
        # the outputs come at a fifth of the state rate and 10 ms late
        for j in range(k + 1):
            tj = j * dt
            if j % 5 == 0 and tj + 0.010 <= t + 1e-12:
                aligner.add_report(tj, _pwm(tj))
        out += aligner.take_ready()
    assert [s.state for s in out] == [f"state {k}" for k in range(1, len(out) + 1)]
    assert len(out) >= 40  # all but the ones the late reports do not cover yet
    for s in out:
        start = s.t_s - dt  # between reports interpolated (holding the last would be 1e-3 off)
        assert s.omega_rad_s == pytest.approx(MODEL.omega_from_pwm(_pwm(start)), rel=1e-4)
        u = MODEL.wrench(s.omega_rad_s)
        assert s.torque_flu_n_m == pytest.approx(u[:3]) and s.thrust_n == pytest.approx(u[3])
    assert aligner.dropped == 0


def test_an_rpm_period_gets_the_mean_wrench_of_its_two_ends():
    aligner = MotorOutputAligner(MODEL, "rpm")
    rpm = [[6000.0 + 10 * k * (i + 1) for i in range(4)] for k in range(3)]
    for k in range(3):
        aligner.add_report(0.004 * k, rpm[k])
    aligner.add_state(0.004, "a")
    aligner.add_state(0.008, "b")
    aligner.add_state(0.012, "c")  # not covered: its end has no report yet
    (s,) = [x for x in aligner.take_ready()]
    w0, w1 = MODEL.omega_from_rpm(rpm[1]), MODEL.omega_from_rpm(rpm[2])
    mean = 0.5 * (np.array(MODEL.wrench(w0)) + np.array(MODEL.wrench(w1)))
    assert s.state == "b" and s.thrust_n == pytest.approx(mean[3])
    assert s.torque_flu_n_m == pytest.approx(mean[:3])


def test_sparse_reports_leave_periods_unpaired_and_stale_states_are_dropped():
    aligner = MotorOutputAligner(MODEL, "pwm", max_gap_s=0.05, buffer_s=0.2)
    aligner.add_report(0.0, _pwm(0.0))
    aligner.add_report(0.1, _pwm(0.1))  # 100 ms apart: too sparse to interpolate
    for k in range(1, 26):
        aligner.add_state(0.004 * k, k)
    assert aligner.take_ready() == []
    assert aligner.dropped == 24  # the periods inside the gap
    for k in range(26, 100):  # no report any more: states older than buffer_s go
        aligner.add_state(0.004 * k, k)
    (first,) = aligner.take_ready()  # its period starts at the report at 0.1 s
    assert first.state == 26
    assert aligner.dropped > 24 + 20
    aligner.add_report(0.05, _pwm(0.05))  # out of order: ignored
    assert aligner.reports == 2


def test_rate_loop_inputs_are_the_attitude_error_the_targets_the_rates_and_the_thrust():
    roll = 0.02  # the target rolled 0.02 rad from level, the vehicle level
    target = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
    dots = [(1.0, 2.0, 3.0)] + [(0.0, 0.0, 0.0)] * (RATE_DOT_TERMS - 1)
    x = rate_loop_inputs((0.0, 0.0, 0.3), (0.1, 0.2, 0.3), dots, target, (0.4, 0.5, 0.6), 12.0)
    assert len(x) == RATE_LOOP_INPUTS
    # the yaw of the vehicle is 0.3 rad off the target's: the error shows it, and the roll
    assert x[0] == pytest.approx(roll, abs=1e-3) and x[2] == pytest.approx(-0.3, abs=1e-2)
    assert x[3:12] == pytest.approx([0.4, 0.5, 0.6, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0])
    assert x[12:-1] == [0.0] * (3 * RATE_DOT_TERMS - 3) and x[-1] == 12.0


def _fc_inputs(rng: np.random.Generator, t_s: float) -> tuple:
    """A flight controller's inputs: slow manoeuvre plus white noise (as a sensor's)."""
    slow = 0.05 * math.sin(2.0 * math.pi * 0.5 * t_s)
    euler = (slow + 0.003 * rng.standard_normal(), 0.003 * rng.standard_normal(), 0.0)
    rates = tuple((0.3 * slow + 0.01 * rng.standard_normal(3)).tolist())
    target = (1.0, 0.0, 0.0, 0.0)
    return euler, rates, target, (0.0, 0.0, 0.0), 8.0 + rng.standard_normal()


@pytest.mark.parametrize("kind", ["pwm", "rpm"])
def test_periods_between_sparse_reports_get_what_the_rate_loop_did_in_between(kind):
    """A flight controller whose motor commands are linear in its inputs (as a rate loop
    about its operating point), reported every fifth period as the commands (pwm) or as
    the rotors' speeds behind their lag (rpm, which passes a good part of the inputs'
    noise): with the inputs the periods in between are reconstructed; without,
    interpolation misses the noise they carry."""
    rng = np.random.default_rng(3)
    gain = rng.normal(0.0, 1.0, (RATE_LOOP_INPUTS, 4)) * 1e3
    gain[-1] = 2e3  # the thrust sent, per newton
    dt = 0.004
    keep = math.exp(-dt / NOMINAL.time_constant_s)
    with_inputs, without = MotorOutputAligner(MODEL, kind), MotorOutputAligner(MODEL, kind)
    truth = {}
    paired = {with_inputs: [], without: []}
    dots = [(0.0, 0.0, 0.0)] * RATE_DOT_TERMS
    prev_rates = None
    # the rotors' omega^2, following the commanded one through the lag (rpm)
    rotor_w2 = None
    for k in range(400):
        t = k * dt
        euler, rates, target, rate_sp, thrust = _fc_inputs(rng, t)
        if prev_rates is not None:
            dots = [tuple((a - b) / dt for a, b in zip(rates, prev_rates, strict=True)), *dots]
        prev_rates = rates
        x = np.array(rate_loop_inputs(euler, rates, dots[:RATE_DOT_TERMS], target, rate_sp, thrust))
        command_w2 = 350.0**2 + x @ gain
        if kind == "pwm":
            omega = np.sqrt(command_w2)
            values = [
                float(m.curve.pwm_for_thrust_us(NOMINAL.k2_n_s2 * w * w))
                for m, w in zip(NOMINAL.motors, omega, strict=True)
            ]
        else:
            # the speed now answers the commands before now
            rotor_w2 = command_w2 if rotor_w2 is None else rotor_w2
            omega = np.sqrt(rotor_w2)
            values = (omega / RAD_S_PER_RPM).tolist()
            rotor_w2 = keep * rotor_w2 + (1.0 - keep) * command_w2
        truth[k] = omega
        for aligner in (with_inputs, without):
            aligner.add_state(t, k)
            if k % 5 == 0:
                aligner.add_report(t, values)
        with_inputs.add_inputs(t, euler, rates, target, rate_sp, thrust)
        for aligner in (with_inputs, without):
            paired[aligner] += aligner.take_ready()
    assert with_inputs.fit.gain() is not None and without.fit.gain() is None
    # a pwm period gets the command at its start, an rpm period its two ends' mean speed
    expected = {
        k: truth[k - 1] if kind == "pwm" else 0.5 * (truth[k - 1] + truth[k]) for k in truth if k
    }
    errors = {}
    for name, aligner in (("with", with_inputs), ("without", without)):
        ready = paired[aligner]
        # before the fit has enough reports, a period between two is paired for its thrust,
        # its torques marked unknown (with the inputs coming; without, as interpolated)
        early = [s.torque_known for s in ready if s.state < 20 and (s.state - 1) % 5]
        assert early and all(early) == (name == "without")
        late = [s for s in ready if s.state > 300 and (s.state - 1) % 5]
        assert all(s.torque_known for s in late)
        errors[name] = max(
            float(np.max(np.abs(np.array(s.omega_rad_s) - expected[s.state]))) for s in late
        )
    assert errors["with"] < 0.1  # rad/s, of about 350
    assert errors["without"] > 1.0


def test_the_inter_sample_fit_waits_for_enough_reports_and_rejects_bad_settings():
    fit = InterSampleFit(2)
    for k in range(2 * FIT_MIN_REPORTS_PER_INPUT + 2):  # two reports before a difference
        assert fit.gain() is None
        fit.add(0.02 * k, [math.sin(k), math.cos(3 * k)], [600.0 + math.sin(k)] * 4)
    assert fit.gain() is not None and fit.gain().shape == (2, 4)
    fit.add(1.0, [math.nan, 0.0], [600.0] * 4)  # a bad input is skipped
    with pytest.raises(MotorOutputError):
        InterSampleFit(0)
    with pytest.raises(MotorOutputError):
        InterSampleFit(3, memory_s=0.0)


def test_the_inter_sample_fit_stays_bounded_along_inputs_its_reports_barely_moved_apart():
    """Two inputs that moved together in every report but for a trace (as exact sensors'
    rate quotients do) leave their difference all but unseen: the fit does not read the
    speeds' noise as a gain along it (which a later step in that direction, a take-off's
    setpoint step, would turn into a large correction)."""
    rng = np.random.default_rng(5)
    fit = InterSampleFit(2)
    for k in range(200):
        u = float(rng.standard_normal())
        x = [u, u + 1e-3 * rng.standard_normal()]
        # omega^2 = 360^2 + 100 u (+ noise): the gain is 100 along the inputs' common direction
        w2 = 360.0**2 + 100.0 * u + rng.standard_normal()
        fit.add(0.02 * k, x, [math.sqrt(w2)] * 4)
    gain = fit.gain()
    assert gain is not None
    assert gain[0] + gain[1] == pytest.approx([100.0] * 4, rel=0.01)
    # along the difference the data say next to nothing: no gain of the noise's making
    assert np.all(np.abs(gain[1] - gain[0]) < 10.0)
