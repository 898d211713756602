"""Sweeps on the virtual rig over a real pty: CSV log, lost port, resume, limits.

The rig is the lock-step one: what a sweep logs, where a fault cuts it and what it resumes
then follow the host's steps, whatever the machine's load (the real-time rig's own tests
are tests/test_bench_rig.py and tests/test_bench_client.py)."""

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
from waiting import STEPPED_LINK, wait_for

from bench import fsr
from bench.client import BenchClient, Limits
from bench.errors import LimitError, PortLostError, SweepFileError
from bench.outputs import fit_rows
from bench.rig import RigOptions, VirtualRig
from bench.sensor_cal import run_sensor_cal
from bench.sweep import SweepSettings, csv_header, plan, read_log, read_manifest, run_sweep
from bench.sweep_rows import measure_creep, step_means
from companion.vehicle import default_truth_path, load_vehicle

FAST = SweepSettings(pwm_step_us=100, settle_s=0.03, average_s=0.03, tare_s=0.03, motors=(1, 2))


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(default_truth_path())


def _rig(vehicle, **options):
    """A lock-step rig at ten times real time."""
    return VirtualRig(vehicle, RigOptions(time_scale=10, lockstep=True, **options))


def _client(rig, **limits):
    client = BenchClient.open(
        rig.port, Limits(slew_us_s=8000, **limits), log=lambda t: None, **STEPPED_LINK
    )
    client.stream(2)
    return client


@pytest.fixture(scope="module")
def cal(vehicle):
    with _rig(vehicle) as rig, _client(rig) as client:
        return run_sensor_cal(client, settle_s=0.02, average_s=0.03)


def test_plan_goes_up_then_back_down_per_motor():
    steps = plan(SweepSettings(pwm_start_us=1100, pwm_stop_us=1400, pwm_step_us=100, motors=(2,)))
    assert [(s.pwm_us, s.direction) for s in steps] == [
        (1100, "up"), (1200, "up"), (1300, "up"), (1400, "up"),
        (1300, "down"), (1200, "down"), (1100, "down"),
    ]  # fmt: skip
    assert [s.index for s in steps] == list(range(7))


def test_csv_header_carries_units():
    header = csv_header(2)
    for name in ("host_time_s", "pwm_us", "adc_1_counts", "thrust_n", "voltage_v", "current_a"):
        assert name in header
    assert "torque_n_m" in header and "board_time_ms" in header


def test_lost_port_keeps_every_row_and_resume_completes_the_sweep(vehicle, cal, tmp_path):
    path = tmp_path / "sweep.csv"
    with _rig(vehicle, faults=[("unplug", 0.5)]) as rig, _client(rig) as client:
        with pytest.raises(PortLostError):
            run_sweep(client, cal, FAST, path)
        assert rig.stop_latency_s("unplug") == 0.0
    first_rows = read_log(path)
    done_first = read_manifest(path)["done"]
    assert len(first_rows) > 50 and 0 < len(done_first["1"]) < 19
    # Every sample received before the cut is in the file: the last one is from after the
    # last completed step.
    assert first_rows[-1]["phase"] in ("settle", "avg")
    with _rig(vehicle) as rig, _client(rig) as client:
        run_sweep(client, cal, FAST, path, resume=True)
    rows = read_log(path)
    assert rows[: len(first_rows)] == first_rows
    manifest = read_manifest(path)
    assert manifest["runs"] == 2
    assert sorted(manifest["done"]["1"]) == list(range(19))
    assert sorted(manifest["done"]["2"]) == list(range(19))
    means = step_means(rows)
    assert {s.pwm_us for s in means[1]} == set(range(1100, 2001, 100))
    assert {r["run"] for r in rows} == {"1", "2"}


def test_thrust_limit_stops_the_sweep_and_the_motor(vehicle, cal, tmp_path):
    path = tmp_path / "sweep.csv"
    with _rig(vehicle) as rig:
        with _client(rig, max_thrust_n=2.0) as client, pytest.raises(LimitError, match="thrust"):
            run_sweep(client, cal, FAST, path)
        assert wait_for(lambda: not rig.board.armed), "the board stayed armed"
        assert rig.board.pwm_us[0] == 1000
    thrust = [float(r["thrust_n"]) for r in read_log(path) if r["thrust_n"]]
    assert max(thrust) > 1.5


def test_an_existing_log_is_never_overwritten(vehicle, cal, tmp_path):
    path = tmp_path / "sweep.csv"
    path.write_text("precious\n")
    with _rig(vehicle) as rig, _client(rig) as client:
        with pytest.raises(SweepFileError, match="--resume"):
            run_sweep(client, cal, FAST, path)
        with pytest.raises(SweepFileError, match="cannot read"):
            run_sweep(client, cal, FAST, path, resume=True)
    assert path.read_text() == "precious\n"


def test_resume_with_other_settings_is_refused(vehicle, cal, tmp_path):
    path = tmp_path / "sweep.csv"
    short = SweepSettings(pwm_start_us=1100, pwm_stop_us=1300, pwm_step_us=100,
                          settle_s=0.02, average_s=0.02, tare_s=0.02, motors=(1,))  # fmt: skip
    with _rig(vehicle) as rig, _client(rig) as client:
        run_sweep(client, cal, short, path)
        with pytest.raises(SweepFileError, match="other settings"):
            run_sweep(client, cal, FAST, path, resume=True)
    with open(path, newline="") as fh:
        assert next(csv.reader(fh)) == csv_header(8)


SHORT = SweepSettings(pwm_start_us=1100, pwm_stop_us=1300, pwm_step_us=100,
                      settle_s=0.02, average_s=0.02, tare_s=0.02, motors=(1,))  # fmt: skip


@pytest.fixture
def swept(vehicle, cal, tmp_path):
    """A finished short sweep log and its manifest."""
    path = tmp_path / "sweep.csv"
    with _rig(vehicle) as rig, _client(rig) as client:
        run_sweep(client, cal, SHORT, path)
    return path


def _resume(vehicle, cal, path):
    with _rig(vehicle) as rig, _client(rig) as client:
        run_sweep(client, cal, SHORT, path, resume=True)


def test_resume_after_a_row_cut_by_a_crash_never_merges_two_rows(vehicle, cal, swept):
    data = swept.read_bytes()
    swept.write_bytes(data[: data.rstrip(b"\r\n").rfind(b",")])  # the last row cut mid-field
    manifest = read_manifest(swept)
    manifest["done"]["1"] = manifest["done"]["1"][:-1]
    manifest["closed"]["1"] = False
    swept.with_name("sweep.csv.json").write_text(json.dumps(manifest))
    _resume(vehicle, cal, swept)
    rows = read_log(swept)  # refuses a row with more fields than the header
    assert all(None not in r and None not in r.values() for r in rows)
    assert {r["run"] for r in rows} == {"1", "2"}


def test_a_complete_last_row_without_its_newline_is_kept_on_resume(vehicle, cal, swept):
    before = read_log(swept)
    swept.write_bytes(swept.read_bytes().rstrip(b"\r\n"))
    _resume(vehicle, cal, swept)
    assert read_log(swept)[: len(before)] == before


@pytest.mark.parametrize(
    ("corrupt", "words"),
    [
        (lambda d: d.replace(b",settle,", b",set\xfftle,", 1), "not UTF-8"),
        (lambda d: d.replace(b",settle,", b",settle,,", 1), "24 fields, the header has 23"),
        (lambda d: d.replace(b",avg,1100,", b",avg,11x0,", 1), "pwm_us '11x0' is not a number"),
    ],
)
def test_a_bad_log_line_refuses_the_resume_before_a_motor_spins(
    vehicle, cal, swept, corrupt, words
):
    bad = corrupt(swept.read_bytes())
    swept.write_bytes(bad)
    with _rig(vehicle) as rig, _client(rig) as client:
        with pytest.raises(SweepFileError, match=rf"sweep.csv:\d+: {words}"):
            run_sweep(client, cal, SHORT, swept, resume=True)
        assert not rig.board.armed and max(rig.board.pwm_us) <= SHORT.pwm_start_us - 100
    assert swept.read_bytes() == bad


@pytest.mark.parametrize(
    ("mutate", "entry"),
    [
        (lambda m: m.pop("settings"), "settings"),
        (lambda m: m.update(runs="two"), "runs"),
        (lambda m: m["done"].pop("1"), "done.1"),
        (lambda m: m.update(closed=[]), "closed"),
    ],
)
def test_a_malformed_manifest_is_a_clear_error_naming_the_entry(swept, mutate, entry):
    path = swept.with_name("sweep.csv.json")
    manifest = json.loads(path.read_text())
    mutate(manifest)
    path.write_text(json.dumps(manifest))
    with pytest.raises(SweepFileError, match=f"sweep.csv.json: {entry}"):
        read_manifest(swept)


def test_a_dwell_measures_the_sensors_creep_apart_from_the_curve(vehicle, tmp_path):
    # At 60x the FSR-402's 60 s creep time constant is 1 s of board time: a 3 s dwell
    # near full thrust.
    path = tmp_path / "sweep.csv"
    settings = replace(FAST, motors=(1,), dwell_s=3.0, pwm_step_us=200, dwell_pwm_us=1800)
    rig = VirtualRig(vehicle, RigOptions(time_scale=60, lockstep=True))
    with rig, _client(rig) as client:
        cal = run_sensor_cal(client, settle_s=0.05, average_s=0.05)
        run_sweep(client, cal, settings, path)
    rows = read_log(path)
    dwell = [r for r in rows if r["phase"] == "dwell"]
    assert {r["pwm_us"] for r in dwell} == {str(settings.dwell_at_us())} == {"1800"}
    creep = measure_creep(rows)[1]
    # Measured: kappa -1 %, tau +16 % (without the plates' settling first, +27 % and -14 %:
    # their own creep rose through the dwell).
    assert creep.kappa == pytest.approx(fsr.CREEP, rel=0.1)
    assert creep.tau_s == pytest.approx(fsr.CREEP_TAU_S / 60, rel=0.25)
    assert 0 < creep.step_share < 2 * fsr.CREEP
    assert measure_creep([r for r in rows if r["phase"] != "dwell"]) == {}

    # Taken out (the calibration refitted on what its sensors felt, then the sweep's own
    # creep subtracted), the curve is near the truth; left in, it reads the creep.
    pwm = np.array([1300.0, 1500.0, 1700.0])  # steps: no interpolation between them
    truth = rig.truth.static_thrust_n(1, pwm)
    (removed,) = fit_rows(rows, vehicle, cal, 2)[0].values()
    (kept,) = fit_rows(rows, vehicle)[0].values()
    removed_error = np.mean(removed.thrust_n(pwm) / truth - 1)
    kept_error = np.mean(kept.thrust_n(pwm) / truth - 1)
    assert abs(removed_error) < 0.3 * kept_error, (removed_error, kept_error)  # -0.05, +0.54 %
    assert not any("not taken out" in w for w in removed.warnings)
    assert "not taken out" in kept.warnings[-1]


def test_a_dwell_outside_the_sweep_or_negative_is_refused():
    with pytest.raises(SweepFileError, match="outside the sweep's range"):
        SweepSettings(dwell_s=1.0, dwell_pwm_us=2100).validate()
    with pytest.raises(SweepFileError, match="dwell must be >= 0"):
        SweepSettings(dwell_s=-1.0).validate()
