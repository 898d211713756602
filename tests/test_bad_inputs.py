"""Every bad file and argument of tests/bad_input_cases.py through the console scripts: one
clear error line naming the input, a non-zero exit, no traceback, no hang. The whole table runs
through the scripts' ``main(argv)`` in fresh interpreters, a few cases per program also as the
real console scripts (a subprocess each)."""

import os
import sys
from concurrent.futures import ThreadPoolExecutor

import pytest

sys.path.insert(0, os.path.dirname(__file__))

from bad_input_cases import (
    CASES,
    NOT_A_PORT,
    Case,
    make_files,
    run_case,
    run_cases_in_one_process,
)

PARALLEL = 4
"""Subprocesses run this many at a time (each is mostly interpreter start-up)."""
INTERPRETERS = 2
"""The table is shared out between this many interpreters, one a core."""
QUICK = (
    "--wait nan",
    "vehicle file /dev/zero",
    "sweep --resume garbage line",
    "bench sweep --pwm-step 0",
)


def _failures(cases, outcomes):
    return [(c.name, o) for c, o in zip(cases, outcomes, strict=True) if not o.ok]


def _in_process(cases, tmp_path):
    """The outcomes of ``cases``, in order, run shared out between ``INTERPRETERS`` fresh
    interpreters."""
    shares = [cases[k::INTERPRETERS] for k in range(INTERPRETERS)]
    with ThreadPoolExecutor(INTERPRETERS) as pool:
        runs = list(pool.map(lambda share: run_cases_in_one_process(share, tmp_path), shares))
    outcomes = {
        c.name: o for s, r in zip(shares, runs, strict=True) for c, o in zip(s, r, strict=True)
    }
    return [outcomes[c.name] for c in cases]


def test_the_table_holds_at_least_forty_distinct_cases():
    assert len(CASES) >= 40
    assert len({c.name for c in CASES}) == len(CASES)


def test_a_few_bad_inputs_of_each_program_are_one_clear_line_from_the_real_scripts(tmp_path):
    cases = [c for c in CASES if c.name in QUICK]
    assert {c.program for c in cases} == {"companion", "sitl", "bench"}
    make_files(tmp_path)
    with ThreadPoolExecutor(PARALLEL) as pool:
        outcomes = list(pool.map(lambda c: run_case(c, tmp_path), cases))
    assert _failures(cases, outcomes) == []


@pytest.mark.slow
def test_every_bad_input_is_one_clear_line_and_a_non_zero_exit(tmp_path):
    make_files(tmp_path)
    assert _failures(CASES, _in_process(CASES, tmp_path)) == []


def test_in_one_process_an_exit_zero_an_unnamed_input_and_a_hang_each_fail(tmp_path):
    cases = [
        Case("exit zero", "companion", ("--version",), "companion"),
        Case("the error names another input", "companion", ("demo", "--seed=-1"), "--wind-speed"),
        Case("hang", "companion", ("fly", "--connect", NOT_A_PORT, "--wait", "60"), "--wait"),
        Case("after a hang", "companion", ("demo", "--seed=-1"), "--seed"),
    ]
    exit_zero, unnamed, hang, after = run_cases_in_one_process(cases, tmp_path, timeout_s=3.0)
    assert exit_zero.exit_code == 0 and not exit_zero.ok
    assert unnamed.exit_code == 2 and "--seed" in unnamed.error_line and not unnamed.ok
    assert hang.exit_code is None and not hang.ok
    assert after.ok
