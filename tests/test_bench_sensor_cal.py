"""Sensor calibration on the virtual rig: automatic load changer, or the user placing weights.

The rig is the lock-step one, so the samples of each load's windows follow the host's steps
whatever the machine's load."""

import re
from dataclasses import replace

import numpy as np
import pytest
from waiting import STEPPED_LINK

from bench.client import BenchClient, Limits
from bench.creep import CreepFit
from bench.errors import CalibrationError
from bench.fsr import GRAVITY_M_S2, HYSTERESIS, felt_force_n, resistance_ohm
from bench.rig import RigOptions, VirtualRig
from bench.rig_model import advance, initial_rig_state, make_rig_truth
from bench.sensor_cal import (
    DEFAULT_LOADS_G,
    CalPoint,
    SensorCalibration,
    felt_loads_n,
    fit_calibration,
    load_calibration,
    load_schedule,
    run_sensor_cal,
    save_calibration,
)
from companion.vehicle import default_truth_path, load_vehicle

HYST = HYSTERESIS / 2


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(default_truth_path())


def _calibrate(rig, prompt=None):
    with BenchClient.open(rig.port, Limits(), log=lambda t: None, **STEPPED_LINK) as client:
        client.stream(2)
        return run_sensor_cal(client, settle_s=0.02, average_s=0.03, prompt=prompt)


def _check_against_truth(rig, cal):
    """Every sensor's fitted law reads the true force within 3 % over the loads used."""
    truth = rig.truth.sensors
    force = np.linspace(0.6, 3.2, 14)
    for i, fit in enumerate(cal.fits):
        r = truth.r_at_1n_ohm[i] * force ** (-truth.exponent[i])
        assert np.max(np.abs(fit.force_n(r) / force - 1)) < 0.03
        assert fit.hysteresis_rel == pytest.approx(truth.hysteresis, abs=0.03)


def test_rig_with_a_load_changer_calibrates_every_sensor(vehicle, tmp_path):
    with VirtualRig(vehicle, RigOptions(time_scale=10, lockstep=True)) as rig:
        cal = _calibrate(rig)
        _check_against_truth(rig, cal)
        assert any(e["kind"] == "load" and e["g"] is None for e in rig.events)
    path = tmp_path / "cal.json"
    save_calibration(cal, path)
    assert load_calibration(path) == cal


def test_manual_rig_prompts_the_user_for_each_weight(vehicle):
    asked = []
    with VirtualRig(vehicle, RigOptions(time_scale=10, lockstep=True, supports_load=False)) as rig:

        def user(text):
            asked.append(text)
            grams = re.search(r"([\d.]+) g rests", text)
            rig.place_weights(float(grams.group(1)) if grams else None)

        cal = _calibrate(rig, prompt=user)
        _check_against_truth(rig, cal)
    assert len(asked) == len(load_schedule((50, 100, 150, 200, 250, 300, 350)))
    assert asked[0].startswith("Lift the motor plates") and asked[1].startswith("Add")
    assert "Remove every weight" in asked[-1]


def test_the_schedule_reaches_every_load_from_below_first_so_the_law_is_unbiased(vehicle):
    # Plates heavier than the smallest load (60 g on a 50 g point): without the opening
    # 0 g, the 50 g "loading" point is read on the unloading branch and tilts the law.
    truth = make_rig_truth(vehicle, np.random.default_rng(3), creep=0.0)
    truth = replace(truth, preload_n=np.full_like(truth.preload_n, 0.6))
    state = initial_rig_state(truth)
    points = []
    for grams, up in load_schedule(DEFAULT_LOADS_G):
        state = advance(truth, state, np.zeros(truth.motors), False, 1.0, grams)
        felt = felt_force_n(truth.sensors, state.sensors)
        r = resistance_ohm(truth.sensors, felt)
        adc = truth.adc_max * truth.r_m_ohm / (truth.r_m_ohm + r)  # the mean of many readings
        points.append((grams, up, adc.tolist()))
    cal = fit_calibration(points, truth.r_m_ohm, truth.adc_max)
    # The law sits half-way between the branches: it reads the true force on average.
    n = truth.sensors.count
    loading = resistance_ohm(truth.sensors, np.full(n, 2.0 * (1 - HYST)))
    unloading = resistance_ohm(truth.sensors, np.full(n, 2.0 * (1 + HYST)))
    for i, fit in enumerate(cal.fits):
        assert fit.b == pytest.approx(-1.0 / truth.sensors.exponent[i], rel=1e-4)
        mean = (fit.force_n(loading[i]) + fit.force_n(unloading[i])) / 2
        assert mean == pytest.approx(2.0, rel=1e-4)


def test_bad_schedules_and_files_are_clear_errors(tmp_path):
    with pytest.raises(CalibrationError, match="3 distinct positive loads"):
        load_schedule([100, 100, 200])
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema": "other"}')
    with pytest.raises(CalibrationError, match="not a bench-sensor-cal/1 file"):
        load_calibration(bad)
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "missing.json")
    with pytest.raises(CalibrationError):
        SensorCalibration.from_dict({"schema": "bench-sensor-cal/1", "sensors": []})


def test_the_calibration_keeps_its_points_and_their_times_through_its_file(tmp_path):
    points = [CalPoint(g, True, (500.0 + g, 400.0 + g), 2.0 * k, 2.0 * k + 1.5)
              for k, g in enumerate((0.0, 50.0, 100.0, 200.0))]  # fmt: skip
    counts = {50.0: (300.0, 280.0), 100.0: (450.0, 430.0), 200.0: (600.0, 590.0)}
    points = [replace(pt, adc=counts.get(pt.grams, (0.0, 0.0))) for pt in points]
    cal = fit_calibration(points, 10000, 1023)
    save_calibration(cal, tmp_path / "cal.json")
    assert load_calibration(tmp_path / "cal.json").points == cal.points == tuple(points)


def test_felt_loads_carry_the_creep_of_the_schedules_history():
    creep = CreepFit(kappa=0.02, tau_s=10.0, residual_rms_n=0.0)
    points = [CalPoint(0.0, True, (0.0,), 0.0, 1.0), CalPoint(100.0, True, (0.0,), 1.0, 1000.0),
              CalPoint(300.0, True, (0.0,), 1000.0, 1000.0)]  # fmt: skip
    load_n = np.array([0.0, 100.0, 300.0]) * 1e-3 * GRAVITY_M_S2
    (felt,) = felt_loads_n(points, [creep]).T
    assert felt[0] == 0.0
    assert felt[1] == pytest.approx(load_n[1] * 1.02)  # held a hundred time constants
    assert felt[2] == pytest.approx(load_n[2] + 0.02 * load_n[1])  # just placed
