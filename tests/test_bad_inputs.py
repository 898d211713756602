"""Every bad file and argument of tests/bad_input_cases.py through the real console scripts
(subprocesses): one clear error line naming the input, a non-zero exit, no traceback, no
hang."""

import os
import sys
from concurrent.futures import ThreadPoolExecutor

import pytest

sys.path.insert(0, os.path.dirname(__file__))

from bad_input_cases import CASES, make_files, run_case

PARALLEL = 4
"""Cases run this many at a time (each is mostly interpreter start-up)."""
QUICK = ("--wait nan", "vehicle file /dev/zero", "sweep --resume garbage line")


def _failures(cases, tmp_path):
    make_files(tmp_path)
    with ThreadPoolExecutor(PARALLEL) as pool:
        outcomes = list(pool.map(lambda c: run_case(c, tmp_path), cases))
    return [(c.name, o) for c, o in zip(cases, outcomes, strict=True) if not o.ok]


def test_the_table_holds_at_least_forty_distinct_cases():
    assert len(CASES) >= 40
    assert len({c.name for c in CASES}) == len(CASES)


def test_a_few_bad_inputs_are_one_clear_line(tmp_path):
    assert _failures([c for c in CASES if c.name in QUICK], tmp_path) == []


@pytest.mark.slow
def test_every_bad_input_is_one_clear_line_and_a_non_zero_exit(tmp_path):
    assert _failures(CASES, tmp_path) == []
