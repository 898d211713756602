import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from companion import frames

finite = st.floats(-1e3, 1e3, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
angle = st.floats(-3.1, 3.1)
euler = st.tuples(angle, st.floats(-1.5, 1.5), angle).map(np.array)


@given(vec3)
def test_ned_nwu_round_trip_both_ways(v):
    assert np.allclose(frames.nwu_to_ned(frames.ned_to_nwu(v)), v)
    assert np.allclose(frames.ned_to_nwu(frames.nwu_to_ned(v)), v)
    assert np.allclose(frames.flu_to_frd(frames.frd_to_flu(v)), v)


def test_ned_down_is_nwu_minus_up():
    assert np.allclose(frames.ned_to_nwu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    assert np.allclose(frames.frd_to_flu([0.1, 0.2, 0.3]), [0.1, -0.2, -0.3])


@given(euler)
def test_euler_conversion_matches_conjugated_rotation(e_ned):
    r_ned = frames.rotation_from_euler(e_ned)
    e_nwu = frames.euler_ned_frd_to_nwu_flu(e_ned)
    assert np.allclose(frames.rotation_from_euler(e_nwu), frames.FLIP @ r_ned @ frames.FLIP)
    assert np.allclose(frames.euler_nwu_flu_to_ned_frd(e_nwu), e_ned)


@given(euler)
def test_quaternion_conversion_matches_euler_conversion(e_ned):
    q_ned = frames.quat_from_euler(e_ned)
    q_nwu = frames.quat_ned_frd_to_nwu_flu(q_ned)
    assert np.allclose(
        frames.rotation_from_quat(q_nwu),
        frames.FLIP @ frames.rotation_from_quat(q_ned) @ frames.FLIP,
    )
    assert np.allclose(frames.quat_nwu_flu_to_ned_frd(q_nwu), q_ned)
    assert np.allclose(frames.euler_from_quat(q_nwu), frames.euler_ned_frd_to_nwu_flu(e_ned))


@given(euler)
def test_quaternion_and_matrix_agree_with_euler(e):
    q = frames.quat_from_euler(e)
    assert np.allclose(frames.rotation_from_quat(q), frames.rotation_from_euler(e))
    assert np.allclose(frames.euler_from_quat(q), e, atol=1e-7)
    assert np.allclose(frames.euler_from_rotation(frames.rotation_from_euler(e)), e, atol=1e-7)


def test_third_column_of_rotation_is_papers_g():
    phi, theta, psi = 0.2, -0.3, 0.7
    g = np.array(
        [
            np.cos(phi) * np.sin(theta) * np.cos(psi) + np.sin(phi) * np.sin(psi),
            np.cos(phi) * np.sin(theta) * np.sin(psi) - np.sin(phi) * np.cos(psi),
            np.cos(phi) * np.cos(theta),
        ]
    )
    assert np.allclose(frames.rotation_from_euler([phi, theta, psi])[:, 2], g)


@given(st.tuples(*[finite] * 6))
def test_inertia_flip_changes_xy_and_xz_sign_only(vals):
    ixx, iyy, izz, ixy, ixz, iyz = vals
    i_frd = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    i_flu = frames.inertia_frd_to_flu(i_frd)
    assert np.allclose(i_flu, [[ixx, -ixy, -ixz], [-ixy, iyy, iyz], [-ixz, iyz, izz]])
    assert np.allclose(frames.inertia_flu_to_frd(i_flu), i_frd)


@settings(max_examples=300, deadline=None)
@given(st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda q: sum(v * v for v in q) > 1e-3))
def test_euler_from_unit_quat_agrees_with_the_rotation_matrix_of_the_quaternion(q):
    unit = np.array(q) / np.linalg.norm(q)
    w, x, y, z = unit
    # away from gimbal lock, where roll and yaw are atan2 of two near-zero numbers
    assume(abs(2.0 * (w * y - z * x)) < 0.999)
    fast = frames.euler_from_unit_quat(*unit.tolist())
    rot = frames.rotation_from_quat(unit)
    assert np.allclose(fast, frames.euler_from_rotation(rot), rtol=0.0, atol=1e-9)
