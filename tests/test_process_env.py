"""companion.process_env: what the console scripts set before numpy loads, in a fresh
interpreter as each script starts."""

import os
import subprocess
import sys

import pytest

from companion.process_env import BLAS_THREAD_VARIABLES

SHOW = (
    "import os, sys; import {module}; print(' '.join(os.environ.get(n, '-') for n in sys.argv[1:]))"
)


def _environment_after_import(module: str, **env: str) -> list[str]:
    base = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    base.pop("MAVLINK20", None)
    out = subprocess.run(
        [sys.executable, "-c", SHOW.format(module=module), "MAVLINK20", *BLAS_THREAD_VARIABLES],
        env={**base, **env}, capture_output=True, text=True, check=True,
    )  # fmt: skip
    return out.stdout.split()


@pytest.mark.parametrize("module", ["companion.cli", "sitl.cli", "bench.cli"])
def test_each_console_script_asks_for_mavlink_2_and_one_blas_thread(module):
    assert _environment_after_import(module) == ["1"] + ["1"] * len(BLAS_THREAD_VARIABLES)


def test_a_users_own_thread_count_is_kept():
    values = _environment_after_import("companion.cli", OPENBLAS_NUM_THREADS="4")
    assert values[1] == "4"
