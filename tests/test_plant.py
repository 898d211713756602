"""The SITL plant that composes the rest: free fall, ground, stepping, determinism, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from plant_cases import (
    VEHICLE,
    command_for_thrusts,
    hover_thrusts_by_hand,
    no_drag,
)

from sitl.plant import Plant, PlantError
from sitl.wind import Wind, WindConfig


def test_free_fall_follows_minus_g_t_squared_over_two():
    plant = Plant(no_drag())
    plant.reset(pos_nwu_m=(1.0, 2.0, 100.0))
    plant.advance(2.0, np.zeros(4), armed=False)
    g = VEHICLE.gravity_m_s2
    s = plant.state
    assert s.pos_nwu_m[2] == pytest.approx(100.0 - 0.5 * g * 2.0**2, abs=1e-9)
    assert s.vel_nwu_m_s[2] == pytest.approx(-g * 2.0, abs=1e-9)
    np.testing.assert_allclose(s.pos_nwu_m[:2], [1.0, 2.0], atol=1e-12)
    # an accelerometer in free fall reads nothing
    np.testing.assert_allclose(plant.specific_force_flu_m_s2, 0.0, atol=1e-12)


def test_resting_on_the_ground_does_not_sink_or_slide_and_lifts_off_above_weight():
    plant = Plant(VEHICLE)
    plant.reset(yaw_rad=0.3)
    below = command_for_thrusts(hover_thrusts_by_hand() * 0.9)
    plant.advance(2.0, below, armed=True)
    s = plant.state
    assert s.on_ground and s.pos_nwu_m[2] == 0.0
    np.testing.assert_allclose(s.vel_nwu_m_s, 0.0, atol=0.0)
    np.testing.assert_allclose(plant.specific_force_flu_m_s2, [0.0, 0.0, VEHICLE.gravity_m_s2])
    above = command_for_thrusts(hover_thrusts_by_hand() * 1.1)
    plant.advance(1.0, above, armed=True)
    assert not plant.state.on_ground and plant.state.pos_nwu_m[2] > 0.1


def test_landing_is_inelastic_and_never_sinks():
    plant = Plant(no_drag())
    plant.reset(pos_nwu_m=(0.0, 0.0, 1.0), quat_nwu_flu=(0.99, 0.1, 0.05, 0.0))
    heights = []
    for _ in range(2000):
        plant.step(np.zeros(4), armed=False)
        heights.append(plant.state.pos_nwu_m[2])
    assert min(heights) >= 0.0
    assert plant.state.on_ground and heights[-1] == 0.0
    assert plant.last_touchdown_speed_m_s == pytest.approx(
        math.sqrt(2 * VEHICLE.gravity_m_s2 * 1.0), rel=1e-3
    )
    # settled level, no bounce after touchdown
    q = plant.state.quat_nwu_flu
    assert abs(q[1]) < 1e-12 and abs(q[2]) < 1e-12
    first_contact = heights.index(0.0)
    assert all(h == 0.0 for h in heights[first_contact:])


def test_step_and_advance_agree():
    a, b = Plant(VEHICLE), Plant(VEHICLE)
    for p in (a, b):
        p.reset(pos_nwu_m=(0.0, 0.0, 5.0), hovering=True, rate_flu_rad_s=(0.1, 0.2, -0.1))
    cmd = a.hover_command() * 1.01
    a.advance(0.1, cmd, armed=True)
    for _ in range(100):
        b.step(cmd, armed=True)
    sa, sb = a.state, b.state
    for name in ("pos_nwu_m", "vel_nwu_m_s", "quat_nwu_flu", "rate_flu_rad_s", "omega_rad_s"):
        np.testing.assert_array_equal(getattr(sa, name), getattr(sb, name))
    assert a.t_s == pytest.approx(0.1)


def test_advance_steps_with_a_list_equals_single_steps_in_turbulence():
    def plant(seed: int) -> Plant:
        wind = Wind(WindConfig.preset("moderate", mean_speed_m_s=3.0), np.random.default_rng(seed))
        p = Plant(VEHICLE, wind=wind)
        p.reset(pos_nwu_m=(0.0, 0.0, 5.0), hovering=True, rate_flu_rad_s=(0.1, 0.2, -0.1))
        return p

    a, b = plant(7), plant(7)
    hover = a.hover_command()
    for k in range(50):
        cmd = hover * (1.0 + 0.02 * math.sin(0.3 * k))
        # chunks that do not line up with any internal update period
        n = 1 + k % 5
        a.advance_steps(n, cmd.tolist(), True)
        for _ in range(n):
            b.step(cmd, armed=True)
    sa, sb = a.state, b.state
    for name in ("pos_nwu_m", "vel_nwu_m_s", "quat_nwu_flu", "rate_flu_rad_s", "omega_rad_s"):
        np.testing.assert_array_equal(getattr(sa, name), getattr(sb, name))
    np.testing.assert_array_equal(a.wind_nwu_m_s, b.wind_nwu_m_s)
    with pytest.raises(PlantError):
        a.advance_steps(-1, hover.tolist(), True)
    with pytest.raises(PlantError):
        a.advance_steps(1, [0.5, math.nan, 0.5, 0.5], True)


def test_runs_are_deterministic_for_a_seed():
    def fly(seed: int) -> np.ndarray:
        wind = Wind(WindConfig.preset("moderate", mean_speed_m_s=3.0), np.random.default_rng(seed))
        plant = Plant(VEHICLE, wind=wind)
        plant.reset(pos_nwu_m=(0.0, 0.0, 10.0), hovering=True)
        plant.advance(1.0, plant.hover_command(), armed=True)
        return plant.state.pos_nwu_m

    np.testing.assert_array_equal(fly(3), fly(3))
    assert np.linalg.norm(fly(3) - fly(4)) > 1e-3


def test_bad_input_is_rejected_and_changes_nothing():
    plant = Plant(VEHICLE)
    plant.reset(pos_nwu_m=(0.0, 0.0, 3.0), hovering=True)
    before = plant.state
    with pytest.raises(PlantError, match="finite"):
        plant.step(np.array([0.5, np.nan, 0.5, 0.5]), armed=True)
    with pytest.raises(PlantError, match="4 entries"):
        plant.step(np.array([0.5, 0.5, 0.5]), armed=True)
    after = plant.state
    np.testing.assert_array_equal(before.pos_nwu_m, after.pos_nwu_m)
    assert plant.t_s == 0.0
    with pytest.raises(PlantError, match="ground"):
        plant.reset(pos_nwu_m=(0.0, 0.0, -1.0))
    with pytest.raises(PlantError, match="physics_rate_hz"):
        Plant(VEHICLE, physics_rate_hz=0.0)
    with pytest.raises(PlantError, match="duration_s"):
        plant.advance(float("inf"), np.zeros(4), armed=True)


def test_state_is_a_copy():
    plant = Plant(VEHICLE)
    plant.reset(pos_nwu_m=(0.0, 0.0, 3.0), hovering=True)
    s = plant.state
    s.pos_nwu_m[:] = 99.0
    assert plant.state.pos_nwu_m[2] == 3.0
