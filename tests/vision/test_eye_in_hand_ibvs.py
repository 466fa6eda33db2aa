"""Seed 000's binocular IBVS with the cameras on the tool (moving "cameras"), on a kinematic rig."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from eyehand.vision.servo.laws import ServoError, binocular_ibvs_twist
from eyehand.vision.servo.sight import sight_coarse_move, sight_goal

# Two cameras 70 mm apart looking down at two dots 70 mm apart; two rims rigid with the rig, 5 mm above the
# dots at the goal. The world's z is up; the cameras' optical axes point down.
X_WL_GOAL = RigidTransform(RollPitchYaw(np.pi, 0, 0), [-0.035, 0.0, 0.125]).GetAsMatrix4()
X_LR = RigidTransform([0.07, 0.0, 0.0]).GetAsMatrix4()
DOTS_W = np.array([[-0.035, 0.0, 0.0], [0.035, 0.0, 0.0]])
DROP = 0.005
RIMS_L = (np.linalg.inv(X_WL_GOAL) @ np.column_stack([DOTS_W + [0, 0, DROP], np.ones(2)]).T).T[:, :3]


def _project(X_CW, p_W):
    p = (X_CW[:3, :3] @ p_W.T).T + X_CW[:3, 3]
    return p[:, :2] / p[:, 2:], p[:, 2]


def _blocks(X_WL):
    blocks = []
    for X_CL in (np.eye(4), np.linalg.inv(X_LR)):
        X_CW = X_CL @ np.linalg.inv(X_WL)
        dots, Z = _project(X_CW, DOTS_W)
        rims_C = (X_CL[:3, :3] @ RIMS_L.T).T + X_CL[:3, 3]
        rim_xy = rims_C[:, :2] / rims_C[:, 2:]
        down_C = X_CW[:3, :3] @ [0.0, 0.0, -1.0]
        goal = sight_goal(rim_xy, DROP, down_C=down_C, Z_rim=rims_C[:, 2])
        blocks.append({"xy": dots, "xy_desired": goal, "Z": Z, "Z_desired": Z, "X_CL": X_CL})
    return blocks


def _step(X_WL, V_L, dt):
    """The rig moved for dt by its twist [v; w] about L in L (first order, re-orthonormalised)."""
    v, w = V_L[:3], V_L[3:]
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    R = X_WL[:3, :3] @ (np.eye(3) + W * dt)
    U, _, Vt = np.linalg.svd(R)
    out = X_WL.copy()
    out[:3, :3], out[:3, 3] = U @ Vt, X_WL[:3, 3] + X_WL[:3, :3] @ v * dt
    return out


START = RigidTransform(RollPitchYaw(0.0, 0.0, np.radians(2.0)), [0.003, -0.002, 0.004]).GetAsMatrix4() @ X_WL_GOAL


def test_one_control_step_reduces_the_error():
    blocks = _blocks(START)
    V_L, (e,) = binocular_ibvs_twist([blocks], gain=2.0, interaction="current", moving="cameras")
    _, (e_next,) = binocular_ibvs_twist([_blocks(_step(START, V_L, 0.05))], gain=2.0, moving="cameras")
    assert np.linalg.norm(e_next) < np.linalg.norm(e)
    # The law of a carried part (the eye-to-hand sign) on the same features drives the error up.
    V_part, _ = binocular_ibvs_twist([blocks], gain=2.0, interaction="current", moving="part")
    _, (e_wrong,) = binocular_ibvs_twist([_blocks(_step(START, V_part, 0.05))], gain=2.0, moving="cameras")
    assert np.linalg.norm(e_wrong) > np.linalg.norm(e)


@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
# 400 steps of 50 ms: the modelled goal turns with the rig, and the error stalls for some 5 s before it
# converges (to 1e-10 by 20 s with every interaction matrix).
def test_the_kinematic_rig_converges_to_the_rims_over_the_dots(interaction):
    X_WL = START
    for _ in range(400):
        V_L, _ = binocular_ibvs_twist([_blocks(X_WL)], gain=2.0, interaction=interaction, moving="cameras")
        X_WL = _step(X_WL, V_L, 0.05)
    # 2 dots in 2 cameras fix 5 of the 6 degrees of freedom (not the turn about the line through the dots, which
    # on the real task the seat's contact sets): the rims end 5 mm straight above their dots.
    rims_W = (X_WL @ np.column_stack([RIMS_L, np.ones(2)]).T).T[:, :3]
    np.testing.assert_allclose(rims_W, DOTS_W + [0, 0, DROP], atol=1e-6)


def test_measured_parallax_is_the_modelled_one_from_the_probe_motion():
    # A camera 30 deg off the vertical: the dot 5 mm below the rim, seen after a 5 mm probe straight down that
    # ends at the goal. The measured goal (from the dot's image motion) is the modelled one to 1e-5 (0.006 px).
    tilt = np.radians(30.0)
    down_C = np.array([0.0, np.sin(tilt), np.cos(tilt)])
    C = np.array([0.01, -0.02, 0.13])
    D = C + 0.005 * down_C
    higher = D + 0.005 * down_C  # the dot in the camera 5 mm higher, before the probe
    shift = D[:2] / D[2] - higher[:2] / higher[2]
    rim = (C[:2] / C[2])[None]
    modelled = sight_goal(rim, 0.005, down_C=down_C, Z_rim=C[2])
    measured = sight_goal(rim, 0.005, down_C=down_C, Z_rim=C[2], probe_shift=shift[None], probe_m=0.005)
    np.testing.assert_allclose(measured, modelled, atol=1e-5)
    np.testing.assert_allclose(modelled, (D[:2] / D[2])[None], atol=1e-12)


def test_bad_input_is_named():
    with pytest.raises(ServoError, match="moving"):
        binocular_ibvs_twist([_blocks(START)], gain=1.0, moving="tool")
    with pytest.raises(ServoError, match="drop_m"):
        sight_goal(np.zeros((1, 2)), 0.0, down_C=[0, 0, 1], Z_rim=0.1)
    with pytest.raises(ServoError, match="probe_m"):
        sight_goal(np.zeros((1, 2)), 0.005, down_C=[0, 0, 1], Z_rim=0.1, probe_shift=np.zeros((1, 2)))
    with pytest.raises(ServoError, match="Z_rim"):
        sight_goal(np.zeros((1, 2)), 0.005, down_C=[0, 0, 1], Z_rim=-0.1)


def test_the_coarse_move_puts_each_rim_over_its_dot():
    # The rig (and the rims with it) displaced from the goal by 40 mm along y, 3 mm in x, 10 mm up and turned
    # 6 deg about the vertical; the coarse move, from the dots and rims in L, must undo that exactly (to 1e-9 m):
    # it is the inverse displacement, expressed in L.
    X_WL = RigidTransform(RollPitchYaw(0, 0, np.radians(6)), [0.003, 0.04, 0.01]).GetAsMatrix4() @ X_WL_GOAL
    X_LW = np.linalg.inv(X_WL)
    p_LD = (X_LW[:3, :3] @ DOTS_W.T).T + X_LW[:3, 3]
    T_L = sight_coarse_move(p_LD, RIMS_L, X_LW[:3, :3] @ [0.0, 0.0, 1.0], DROP)
    moved_W = (X_WL @ T_L @ np.column_stack([RIMS_L, np.ones(2)]).T).T[:, :3]
    np.testing.assert_allclose(moved_W, DOTS_W + [0, 0, DROP], atol=1e-9)
    np.testing.assert_allclose(X_WL @ T_L @ X_LW @ X_WL, X_WL_GOAL, atol=1e-9)  # the rig's own goal, too


def test_the_coarse_move_names_degenerate_input():
    up = [0.0, 0.0, 1.0]
    with pytest.raises(ServoError, match="coincide"):
        sight_coarse_move([[0, 0, 0.1], [0, 0, 0.2]], RIMS_L, up, DROP)  # the dots one above the other
    with pytest.raises(ServoError, match="drop_m"):
        sight_coarse_move(RIMS_L, RIMS_L, up, 0.0)
    with pytest.raises(ServoError, match="2 x 3"):
        sight_coarse_move(RIMS_L[:1], RIMS_L, up, DROP)
    with pytest.raises(ServoError, match="finite"):
        sight_coarse_move(RIMS_L, RIMS_L * np.nan, up, DROP)
    with pytest.raises(ServoError, match="non-zero"):
        sight_coarse_move(RIMS_L, RIMS_L, [0.0, 0.0, 0.0], DROP)
