"""The one progress bar: whole lines into a log, an ETA, the bench's callback, off when asked."""

from __future__ import annotations

import io
import subprocess
import sys

from companion.progress import Progress


def test_into_a_log_it_writes_whole_lines_and_ends_at_the_total():
    stream = io.StringIO()
    with Progress("sweep", 2, unit="flight", stream=stream) as bar:
        bar.advance()
        bar.advance(text="last")
    text = stream.getvalue()
    assert "\r" not in text
    last = text.splitlines()[-1]
    assert last.startswith("sweep: 100%") and "2/2" in last and "last" in last
    assert "<" in last  # elapsed<remaining: tqdm's ETA


def test_the_bench_callback_moves_to_done_of_total():
    stream = io.StringIO()
    bar = Progress("bench sweep", stream=stream)
    show = bar.callback()
    show(3, 10, "motor 1 1500 us up")
    assert (bar.done, bar.total) == (3, 10)
    show(10, 10, "motor 4 1000 us down")
    bar.close()
    assert "10/10" in stream.getvalue().splitlines()[-1]


def test_disabled_it_writes_nothing():
    stream = io.StringIO()
    with Progress("quiet", 5, enabled=False, stream=stream) as bar:
        bar.advance(5)
    assert stream.getvalue() == ""


def test_a_sweep_keeps_stdout_for_its_result_and_quiet_silences_stderr(tmp_path):
    def sweep(*extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "sitl.cli", "sweep", "--param-errors", "0", "--seeds", "1",
             "--controllers", "inverse-dynamics", "--adaptive", "on", "--duration", "0.5",
             "--workers", "1", *extra],
            capture_output=True, text=True, timeout=120, check=False,
        )  # fmt: skip

    shown = sweep("--results", str(tmp_path / "a.jsonl"))
    assert shown.returncode == 0, shown.stderr
    assert "sitl sweep: 100%" in shown.stderr and "1/1" in shown.stderr
    assert "%" not in shown.stdout.replace("vehicle-s/s", "")
    quiet = sweep("--results", str(tmp_path / "b.jsonl"), "--quiet")
    assert quiet.returncode == 0 and "sitl sweep: 100%" not in quiet.stderr
    as_json = sweep("--results", str(tmp_path / "c.jsonl"), "--json")
    assert as_json.returncode == 0 and "%|" not in as_json.stderr
    assert as_json.stdout.startswith("{")
