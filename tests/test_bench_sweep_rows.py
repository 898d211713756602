"""Sweep-log rows to step means and creep (bench.sweep_rows); the creep measured on a
virtual rig's sweep is in tests/test_bench_sweep.py."""

import pytest

from bench.sweep_rows import step_means


def test_step_means_reference_each_branch_to_its_own_tare():
    rows = []

    def row(phase, force, step="", direction="", pwm=1000):
        rows.append(
            {
                "motor": "1",
                "run": "1",
                "phase": phase,
                "force_n": str(force),
                "step": str(step),
                "direction": direction,
                "pwm_us": str(pwm),
                "rpm": "",
                "torque_n_m": "",
                "current_a": "",
            }
        )

    row("tare_open", 1.0)
    row("avg", 2.0, 0, "up", 1500)
    row("avg", 2.2, 0, "up", 1500)
    row("avg", 2.5, 1, "down", 1500)
    row("tare_close", 1.3)
    (up, down) = step_means(rows)[1]
    assert up.thrust_n == pytest.approx(1.1) and up.direction == -1 and up.n == 2
    assert down.thrust_n == pytest.approx(1.2) and down.direction == 1
