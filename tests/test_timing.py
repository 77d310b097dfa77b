"""The time window: Eqs. (9)-(11) against hand-computed values, other directions, empty windows."""

import numpy as np
import pytest

from iiir.timing import box_window, carried_poses, window_times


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
