import json
import logging
import subprocess
import sys
from dataclasses import replace

import pytest

from sitl.harness import FlightConfig
from sitl.sweep import (
    ResultWriter,
    SweepError,
    SweepSpec,
    read_results,
    run_sweep,
    sweep_points,
)

SHORT = replace(FlightConfig(), duration_s=1.5)


def _small_spec(**kw):
    args = dict(
        errors=(-0.2, 0.3),
        controllers=("inverse-dynamics",),
        adaptive=(True,),
        seeds=(0, 1),
        base=SHORT,
    )
    args.update(kw)
    return SweepSpec(**args)


def test_grid_holds_every_combination_once():
    spec = SweepSpec(seeds=(0, 1, 2))
    points = sweep_points(spec)
    assert len(points) == 13 * 2 * 2 * 3
    assert len({p.key for p in points}) == len(points)
    assert {p.config.param_error for p in points} == set(spec.errors)
    assert all(not p.config.record for p in points)


def test_bad_grid_is_refused():
    with pytest.raises(SweepError, match="controller"):
        SweepSpec(controllers=("pid",))
    with pytest.raises(SweepError, match="empty"):
        SweepSpec(seeds=())
    with pytest.raises(SweepError, match="> -1"):
        SweepSpec(errors=(-1.5,))


def test_local_pool_gives_the_same_results_as_one_process(tmp_path):
    spec = _small_spec()
    one = run_sweep(spec, tmp_path / "one.jsonl", workers=1)
    two = run_sweep(spec, tmp_path / "two.jsonl", workers=2)
    assert one.points == two.points == 4
    assert one.vehicle_s == pytest.approx(4 * 1.5, rel=0.05)
    a = {
        r["key"]: r["summary"]["rms_position_error_m"] for r in read_results(tmp_path / "one.jsonl")
    }
    b = {
        r["key"]: r["summary"]["rms_position_error_m"] for r in read_results(tmp_path / "two.jsonl")
    }
    assert a == b
    assert all(v > 0 for v in a.values())


def test_dask_cluster_gives_identical_results_for_identical_seeds(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = _small_spec(seeds=(3,))
    local = run_sweep(spec, tmp_path / "local.jsonl", workers=1)
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
    ) as cluster:
        remote = run_sweep(spec, tmp_path / "dask.jsonl", scheduler=cluster.scheduler_address)
    assert local.flown == remote.flown == 2
    a = {r["key"]: r["summary"] for r in read_results(tmp_path / "local.jsonl")}
    b = {r["key"]: r["summary"] for r in read_results(tmp_path / "dask.jsonl")}
    assert a.keys() == b.keys()
    for key in a:
        assert a[key]["rms_position_error_m"] == b[key]["rms_position_error_m"]
        assert a[key]["identified"] == b[key]["identified"]


def test_interrupted_sweep_resumes_without_redoing_finished_points(tmp_path):
    spec = _small_spec()
    out = tmp_path / "sweep.jsonl"
    seen = []

    def stop_after_first(row):
        seen.append(row["key"])
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out, workers=1, on_row=stop_after_first)
    kept = read_results(out)
    assert [r["key"] for r in kept] == seen
    with pytest.raises(SweepError, match="--resume"):
        run_sweep(spec, out, workers=1)
    again = run_sweep(spec, out, workers=1, resume=True)
    assert again.skipped == 1
    assert again.flown == 3
    rows = read_results(out)
    assert len(rows) == 4
    assert len({r["key"] for r in rows}) == 4
    assert rows[0] == kept[0]


def test_torn_last_line_is_dropped_and_overwritten(tmp_path):
    out = tmp_path / "sweep.jsonl"
    writer = ResultWriter(out)
    writer.write({"key": "a", "config": {}, "summary": {"sim_s": 1.0}})
    writer.close()
    with out.open("a") as f:
        f.write('{"key": "b", "conf')
    assert [r["key"] for r in read_results(out)] == ["a"]
    writer = ResultWriter(out)
    writer.write({"key": "c", "config": {}, "summary": {"sim_s": 1.0}})
    writer.close()
    assert [r["key"] for r in read_results(out)] == ["a", "c"]


def test_a_complete_last_row_without_its_newline_is_kept(tmp_path):
    out = tmp_path / "sweep.jsonl"
    out.write_text('{"key": "a", "config": {}, "summary": {}}')
    assert [r["key"] for r in read_results(out)] == ["a"]
    writer = ResultWriter(out)
    writer.write({"key": "b", "config": {}, "summary": {}})
    writer.close()
    assert [r["key"] for r in read_results(out)] == ["a", "b"]


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ('{"key": "a", "config": {}, "summary": {}}\ngarbage\n', 2),
        ('{"key": "a", "config": {}, "summary": {}}\n[1, 2]\n{"key": "b"}', 2),
        ('{"key": "a", "summary": {}}\n{"key": 3, "summary": {}}\n', 2),
        ('\xff\n{"key": "a", "summary": {}}\n', 1),
    ],
)
def test_a_bad_line_of_a_results_file_is_named_before_anything_is_appended(tmp_path, text, line):
    out = tmp_path / "sweep.jsonl"
    out.write_bytes(text.encode("latin-1"))
    with pytest.raises(SweepError, match=f"sweep.jsonl:{line}: not a result row"):
        read_results(out)
    with pytest.raises(SweepError, match=f":{line}:"):
        run_sweep(_small_spec(), out, workers=1, resume=True)
    assert out.read_bytes() == text.encode("latin-1")


def test_sweep_cli_prints_one_json_object(tmp_path):
    out = tmp_path / "cli.jsonl"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sitl.cli",
            "sweep",
            "--param-errors",
            "0,0.4",
            "--controllers",
            "state-feedback",
            "--adaptive",
            "on",
            "--seeds",
            "1",
            "--duration",
            "1.0",
            "--workers",
            "2",
            "--results",
            str(out),
            "--json",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["points"] == 2
    assert summary["output"] == str(out)
    assert summary["vehicle_s"] == pytest.approx(2.0, rel=0.05)
    assert summary["wall_s"] > 0
    assert len(read_results(out)) == 2


def test_sweep_flies_any_vehicle_file(tmp_path):
    from companion.vehicle import default_truth_path, load_vehicle, save_vehicle

    heavy = load_vehicle(default_truth_path()).with_param_error(0.15)
    path = tmp_path / "heavy.toml"
    save_vehicle(heavy, path)
    base = replace(SHORT, truth_path=str(path), nominal_path=str(path))
    spec = _small_spec(errors=(0.0,), seeds=(0,), base=base)
    run_sweep(spec, tmp_path / "heavy.jsonl", workers=1)
    (row,) = read_results(tmp_path / "heavy.jsonl")
    assert row["summary"]["truth"]["mass_kg"] == pytest.approx(0.7 * 1.15)
    assert row["config"]["truth_path"] == str(path)
    assert row["summary"]["rms_position_error_m"] < 0.05


def test_sweep_cli_start_option_reaches_every_flight():
    import argparse

    from sitl.sweep_cli import add_arguments, spec_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    spec = spec_from_args(parser.parse_args(["--start", "takeoff", "--param-errors", "0,0.4"]))
    points = sweep_points(spec)
    assert points and all(p.config.start == "takeoff" for p in points)
    default = spec_from_args(parser.parse_args(["--param-errors", "0"]))
    assert all(p.config.start == "hover" for p in sweep_points(default))


def test_resume_with_other_flight_settings_is_refused(tmp_path):
    from dataclasses import replace

    spec = _small_spec(errors=(0.3,), seeds=(0,))
    out = tmp_path / "sweep.jsonl"
    run_sweep(spec, out, workers=1)
    other = _small_spec(errors=(0.3,), seeds=(0,), base=replace(SHORT, start="takeoff"))
    with pytest.raises(SweepError, match=r"start='hover'.*start='takeoff'"):
        run_sweep(other, out, workers=1, resume=True)
    assert run_sweep(spec, out, workers=1, resume=True).skipped == 1
