"""The time window: Eqs. (9)-(11) against hand-computed values, other directions, empty windows."""

import numpy as np
import pytest

from iiir.inspect.timing import box_window, carried_poses, window_times


def test_eqs_9_to_11_hand_computed():
    # P'_t,x = -850, n'_t,x = 0.62, d = 250: P'_c,x(0) = -850 + 155 = -695 (Eq. (9) at t = 0)
    camera_x0 = -850.0 + 250.0 * 0.62
    w = box_window([camera_x0, 0.0, 0.0], 33.8, (-300.0, 300.0))
    assert w.ok
    assert w.t1 == pytest.approx((-300.0 + 695.0) / 33.8)  # Eq. (10): 11.686 s
    assert w.t2 == pytest.approx((300.0 + 695.0) / 33.8)  # Eq. (11): 29.438 s


def test_poses_along_the_window():
    T0 = np.eye(4)
    T0[:3, 3] = [-695.0, 470.0, 170.0]
    w = box_window(T0[:3, 3], 33.8, (-300.0, 300.0))
    t = window_times(w, 0.5)
    assert t[0] == pytest.approx(w.t1) and t[-1] <= w.t2 + 1e-9
    assert np.allclose(np.diff(t), 0.5)
    P = carried_poses(T0, t, 33.8)
    np.testing.assert_allclose(P[:, 0, 3], -695.0 + 33.8 * t)  # Eq. (9)
    np.testing.assert_allclose(P[:, 1:3, 3], np.broadcast_to([470.0, 170.0], (len(t), 2)))
    assert P[0, 0, 3] == pytest.approx(-300.0)


def test_other_belt_directions():
    back = box_window([695.0, 0.0, 0.0], 33.8, (-300.0, 300.0), direction=(-1.0, 0.0, 0.0))
    assert back.t1 == pytest.approx(395.0 / 33.8) and back.t2 == pytest.approx(995.0 / 33.8)
    slant = box_window([-695.0, 0.0, 0.0], 33.8, (-300.0, 300.0), direction=(1.0, 1.0, 0.0))
    assert slant.t1 == pytest.approx(395.0 / (33.8 / np.sqrt(2)))
    across = box_window([0.0, 0.0, 0.0], 33.8, (-300.0, 300.0), direction=(0.0, 1.0, 0.0))
    assert across.ok and across.t1 == 0.0 and np.isinf(across.t2)
    never = box_window([-695.0, 0.0, 0.0], 33.8, (-300.0, 300.0), direction=(0.0, 1.0, 0.0))
    assert never.status == "empty" and "does not move" in never.reason


def test_empty_and_clipped_windows():
    past = box_window([400.0, 0.0, 0.0], 33.8, (-300.0, 300.0))
    assert past.status == "empty" and "already left" in past.reason
    inside = box_window([0.0, 0.0, 0.0], 33.8, (-300.0, 300.0))
    assert inside.t1 == 0.0 and inside.detail.t1_unclipped < 0
    assert window_times(past, 0.5).size == 0
    with pytest.raises(ValueError, match="x range"):
        box_window([0, 0, 0], 33.8, (300.0, -300.0))
    with pytest.raises(ValueError, match="speed"):
        box_window([0, 0, 0], 0.0, (-300.0, 300.0))
    with pytest.raises(ValueError, match="direction"):
        box_window([0, 0, 0], 33.8, (-300.0, 300.0), direction=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="dt"):
        window_times(inside, 0.0)


def test_a_short_run_at_the_edge_of_the_reach_is_found():
    """A UR5 cell (belt at 41.5 mm/s along (0.64, -0.76, -0.03)) whose camera pose for the
    plate is reachable when the scan is taken and leaves the arm's reach within 2 s, before
    the next of 16 poses spread over the horizon. The closed form solves every pose, so the
    run is found; before, the multi-start IK missed the first pose near the edge of the
    reach and the plan said the robot reaches no camera pose (one-off: 1 of 18 random
    cells). Every pose in the window is reproduced by forward kinematics within the limits."""
    from iiir.inspect.timing import robot_window
    from iiir.kinematics.robot import Robot

    robot = Robot("ur5")
    # the plan's camera pose for the plate in that cell, as `iiir plan` wrote it
    camera2robot_t0 = np.array(
        [
            [0.9964189977583141, -0.04361785347922603, 0.0724338578579221, 552.6576568349454],
            [-0.08423233616529867, -0.43755134244498783, 0.8952394854276285, -392.6351291341929],
            [-0.007354892959996767, -0.8981349038883044, -0.4396585038039106, 186.54622743664765],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    direction = np.array([0.6438523073188642, -0.7644826829504252, -0.03194422998124161])
    speed = 41.549626185477464
    w = robot_window(robot, camera2robot_t0, speed, direction, horizon_s=120.0, step_s=0.5)
    assert w.ok and w.t1 == 0.0 and 0.5 <= w.t2 < 8.0, (w.status, w.reason, w.t2)
    t = np.arange(0.0, w.t2 + 1e-9, 0.5)
    poses = carried_poses(camera2robot_t0, t, speed, direction)
    solved = robot.ik_trajectory(poses, "camera", q_start=w.detail.q_t1)
    assert solved.success.all() and robot.within_limits(solved.joints).all()
    reached = robot.fk(solved.joints, "camera")
    np.testing.assert_allclose(reached[:, :3, 3], poses[:, :3, 3], atol=0.01)
