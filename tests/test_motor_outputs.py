"""The flight controller's motor outputs paired in time with the measured states."""

import math

import numpy as np
import pytest

from companion.inter_sample_fit import RATE_DOT_TERMS, RATE_LOOP_INPUTS, rate_loop_inputs
from companion.motor_output_model import RAD_S_PER_RPM, MotorOutputModel
from companion.motor_outputs import MotorOutputAligner
from companion.vehicle import default_nominal_path, load_vehicle

NOMINAL = load_vehicle(default_nominal_path())
MODEL = MotorOutputModel(NOMINAL)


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
