"""The 6R robot against independent kinematics, IK round trips, branches, limits and bad input."""

import json
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import iiir.kinematics.ik
from iiir.cli import main
from iiir.frames import make_transform, normal_from_angles
from iiir.inspect.targeting import camera_pose
from iiir.inspect.timing import reachable_interval
from iiir.kinematics import sensitivity
from iiir.kinematics.robot import ROBOTS_DIR, Robot


def _published_joints(name):
    """(origin xyz [m], rpy, axis) of each joint, read from the URDF text without pytorch."""
    text = (ROBOTS_DIR / f"{name}.urdf").read_text()
    joints = []
    for block in re.findall(r"<joint .*?</joint>", text, re.S):
        xyz = [float(v) for v in re.search(r'xyz="([^"]+)"', block).group(1).split()]
        rpy = [float(v) for v in re.search(r'rpy="([^"]+)"', block).group(1).split()]
        axis = re.search(r'<axis xyz="([^"]+)"', block)
        joints.append(
            (np.array(xyz), rpy, None if axis is None else np.array(axis.group(1).split(), float))
        )
    return joints


def _hand_fk(name, q):
    """Independent FK: compose each joint's origin, then its rotation about its axis (mm)."""
    T = np.eye(4)
    k = 0
    for xyz, rpy, axis in _published_joints(name):
        T = T @ make_transform(Rotation.from_euler("xyz", rpy), xyz * 1000.0)
        if axis is not None:
            T = T @ make_transform(Rotation.from_rotvec(q[k] * axis), np.zeros(3))
            k += 1
    return T


@pytest.fixture(scope="module")
def irb():
    return Robot("abb_irb2400")


@pytest.fixture(scope="module")
def ur5():
    return Robot("ur5")


def test_irb2400_fk_at_hand_computed_poses(irb):
    T = irb.fk(np.zeros(6))[0]
    np.testing.assert_allclose(
        T[:3, 3], [940.0, 0.0, 1455.0], atol=1e-9
    )  # 100+258+497+85, 615+705+135
    np.testing.assert_allclose(T[:3, 2], [1.0, 0.0, 0.0], atol=1e-12)  # tool0 Z out of the flange
    T = irb.fk([np.pi / 2, 0, 0, 0, 0, 0])[0]
    np.testing.assert_allclose(T[:3, 3], [0.0, 940.0, 1455.0], atol=1e-9)
    T = irb.fk([0, np.pi / 2, 0, 0, 0, 0])[0]  # upper arm forward: 100 + 705 + 135, 615 - 840
    np.testing.assert_allclose(T[:3, 3], [940.0, 0.0, -225.0], atol=1e-9)


@pytest.mark.parametrize("name", ["abb_irb2400", "ur5"])
def test_fk_matches_independent_composition(name):
    robot = Robot(name)
    rng = np.random.default_rng(1)
    q = rng.uniform(robot.lower, robot.upper, (20, 6))
    T = robot.fk(q)
    for k in range(len(q)):
        # pytorch-kinematics parses the URDF in float32 (then float64): ~1e-6 mm
        H = _hand_fk(name, q[k])
        np.testing.assert_allclose(T[k][:3, 3], H[:3, 3], atol=1e-4)
        np.testing.assert_allclose(T[k][:3, :3], H[:3, :3], atol=1e-6)


@pytest.mark.parametrize("name", ["abb_irb2400", "ur5"])
def test_jacobian_matches_finite_differences(name):
    robot = Robot(name)
    q = np.random.default_rng(2).uniform(robot.lower, robot.upper, 6) * 0.5
    J = robot.jacobian(q, "camera")[0]
    h = 1e-6
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        Tp, Tm = robot.fk(q + dq, "camera")[0], robot.fk(q - dq, "camera")[0]
        np.testing.assert_allclose((Tp[:3, 3] - Tm[:3, 3]) / (2 * h), J[:3, j], atol=1e-4)
        dR = Rotation.from_matrix(Tp[:3, :3] @ Tm[:3, :3].T).as_rotvec() / (2 * h)
        np.testing.assert_allclose(dR, J[3:, j], atol=1e-6)


@pytest.mark.parametrize("name", ["abb_irb2400", "ur5"])
def test_ik_round_trip_of_random_reachable_poses(name):
    robot = Robot(name)
    q = np.random.default_rng(3).uniform(robot.lower * 0.9, robot.upper * 0.9, (40, 6))
    res = robot.ik(robot.fk(q))
    assert res.success.all()
    assert res.position_error_mm.max() < 1e-3 and res.orientation_error_rad.max() < 1e-5
    assert robot.within_limits(res.joints).all()
    back = robot.fk(res.joints)
    np.testing.assert_allclose(back, robot.fk(q), atol=1e-3)


@pytest.mark.parametrize("name", ["abb_irb2400", "ur5"])
def test_closed_form_branches_all_reproduce_the_pose(name):
    robot = Robot(name)
    q = np.random.default_rng(4).uniform(robot.lower * 0.8, robot.upper * 0.8, (100, 6))
    T = robot.fk(q)
    sols = robot.ik_closed_form(T)
    for k in range(len(q)):
        valid = ~np.isnan(sols[k, :, 0])
        assert valid.sum() >= 2
        Tk = robot.fk(sols[k, valid])
        np.testing.assert_allclose(Tk, np.broadcast_to(T[k], Tk.shape), atol=1e-7)
        # the configuration we started from is one of the branches (angles mod 2 pi)
        d = np.angle(np.exp(1j * (sols[k, valid] - q[k])))
        assert np.min(np.abs(d).max(axis=1)) < 1e-7


def test_an_arm_without_a_closed_form_says_so():
    other = Robot("ur5")
    other.name = "ur5_edited"  # a description the closed forms do not know
    assert not other.has_closed_form
    with pytest.raises(ValueError, match="no closed-form IK for ur5_edited"):
        other.ik_closed_form(np.eye(4))


def _following(n=600, x0=-300.0):
    n_t = normal_from_angles(-45.0, 28.7)
    return np.array(
        [camera_pose([x0 + 33.8 * k / 60.0, 650.0, 45.0], n_t, 250.0) for k in range(n)]
    )


def test_trajectory_stays_on_one_branch(irb):
    poses = _following()
    res = irb.ik_trajectory(poses, "camera")
    assert res.success.all() and res.position_error_mm.max() < 1e-3
    steps = np.abs(np.diff(res.joints, axis=0)).max()
    assert steps < 0.01  # 0.56 mm of travel per pose moves no joint by more than 0.01 rad
    # the same closed-form branch all along
    sols = irb.ik_closed_form(poses, "camera")
    branch = [
        np.argmin(np.abs(np.angle(np.exp(1j * (sols[k] - res.joints[k])))).max(axis=1))
        if True
        else 0
        for k in range(0, 600, 50)
    ]
    assert len(set(branch)) == 1


def test_the_closed_form_path_equals_the_numerical_one(irb, monkeypatch):
    """The spherical wrist's trajectory from the tracked closed form is the numerical
    solver's, on the same branch, from the same start."""
    poses = _following(300)
    q0 = irb.ik(poses[:1] @ irb.flange2camera).joints[0]
    fast = irb.ik_trajectory(poses, "camera", q_start=q0)
    monkeypatch.setattr(iiir.kinematics.ik, "trajectory_closed_form", lambda *a: None)
    slow = irb.ik_trajectory(poses, "camera", q_start=q0)
    assert fast.success.all() and slow.success.all()
    np.testing.assert_allclose(fast.joints, slow.joints, atol=1e-6)
    assert fast.position_error_mm.max() < 1e-6  # the closed form is exact


def test_unreachable_poses_are_flagged_not_solved(irb):
    poses = _following(60)
    poses[20:25, 0, 3] += 3000.0  # 3 m away: out of reach
    res = irb.ik_trajectory(poses, "camera")
    assert not res.success[20:25].any()
    assert res.success[:20].all() and res.success[25:].all()
    far = make_transform(np.eye(3), [5000.0, 0.0, 0.0])
    assert not irb.ik(far).success[0]


@pytest.mark.parametrize("name", ["abb_irb2400", "ur5"])
def test_a_path_that_leaves_the_reach_is_tracked_by_the_closed_form(name, monkeypatch):
    """Poses out of reach are flagged and the path picks up again after them, all from the
    closed form (the numerical solver is not called)."""
    robot = Robot(name)
    poses = _following(60) if name == "abb_irb2400" else _following(60, x0=-170.0)
    if name == "ur5":
        poses[:, 1, 3] -= 250.0  # the UR5 follows the part nearer its base
        poses[:, 2, 3] += 55.0
    poses[20:25, 0, 3] += 3000.0
    q0 = robot.ik(poses[:1] @ robot.flange2camera).joints[0]

    def no_numerical(*a, **k):
        raise AssertionError("the numerical path was taken")

    monkeypatch.setattr(iiir.kinematics.ik, "_coarse_to_fine", no_numerical)
    res = robot.ik_trajectory(poses, "camera", q_start=q0)
    assert not res.success[20:25].any()
    assert res.success[:20].all() and res.success[25:].all()
    assert res.position_error_mm[res.success].max() < 1e-6
    assert np.abs(np.diff(res.joints[25:], axis=0)).max() < 0.01  # one branch after the gap


def test_poses_only_reachable_outside_the_limits_are_flagged(irb):
    rng = np.random.default_rng(5)
    q = rng.uniform(irb.lower, irb.upper, (200, 6))
    q[:, 2] = rng.uniform(1.2, 1.5, 200)  # joint 3 beyond its upper limit 1.1345
    T = irb.fk(q)
    sols = irb.ik_closed_form(T)
    inside = np.array([irb.within_limits(s[~np.isnan(s[:, 0])]).any() for s in sols])
    only_outside = T[~inside][:5]
    assert len(only_outside) >= 3
    res = irb.ik(only_outside)
    assert not res.success.any()


def test_joint_rates_and_limits(irb):
    res = irb.ik_trajectory(_following(120), "camera")
    rates = irb.check_rates(res.joints, 1 / 60)
    assert rates["speed_ok"] and max(rates["speed_ratio"]) < 0.05
    fast = irb.check_rates(res.joints, 1 / 60 / 500)  # the same path 500 times faster
    assert not fast["speed_ok"]
    qd = irb.following_joint_speeds(res.joints[:1], [33.8, 0, 0])
    v = irb.jacobian(res.joints[:1], "camera")[0] @ qd[0]
    np.testing.assert_allclose(v, [33.8, 0, 0, 0, 0, 0], atol=1e-9)


def test_reachable_interval_along_the_belt(irb):
    template = _following(1)[0]
    x = np.arange(-2000.0, 2000.0, 50.0)
    out = reachable_interval(irb, template, x, velocity_mm_s=[33.8, 0, 0])
    assert out.x_min < template[0, 3] < out.x_max
    assert out.x_max - out.x_min > 500.0
    inside = (x >= out.x_min) & (x <= out.x_max)
    assert out.reachable[inside].all()
    assert not out.reachable[[0, -1]].any()  # 2 m out along the belt is beyond reach


def test_link_offset_sensitivity_matches_an_edited_description(irb, tmp_path):
    import pytorch_kinematics as pk
    import torch

    q = np.array([[1.6, 1.0, 1.0, -0.6, -1.5, -1.5]])
    S = sensitivity.offset_sensitivity(irb, q)
    text = (
        (ROBOTS_DIR / "abb_irb2400.urdf").read_text().replace('xyz="0.497 0 0"', 'xyz="0.498 0 0"')
    )
    chain = pk.build_serial_chain_from_urdf(text, "tool0").to(dtype=torch.float64)
    T2 = chain.forward_kinematics(torch.tensor(q)).get_matrix().numpy()[0]
    T2[:3, 3] *= 1000.0
    T2 = T2 @ irb.camera2flange
    T1 = irb.fk(q, "camera")[0]
    np.testing.assert_allclose(T2[:3, 3] - T1[:3, 3], S[0, :3, 4 * 3 + 0], atol=1e-4)


def test_bad_inputs(irb):
    with pytest.raises(ValueError, match="unknown robot"):
        Robot("kuka")
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        irb.ik(np.zeros((2, 3, 3)))
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        irb.ik_trajectory([bad])
    with pytest.raises(ValueError, match="frame"):
        irb.ik(np.eye(4), frame="tcp")
    with pytest.raises(ValueError, match="increasing"):
        reachable_interval(irb, np.eye(4), np.array([1.0, 0.0]))


def test_cli_ik(tmp_path, capsys):
    poses = tmp_path / "poses.json"
    poses.write_text(json.dumps({"frame": "camera", "poses": _following(10).tolist()}))
    out = tmp_path / "ik.json"
    assert main(["ik", str(poses), "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result) >= {"joints", "success", "position_error_mm", "orientation_error_rad"}
    assert len(result["joints"]) == 10 and all(result["success"])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"frame": "wrist", "poses": []}))
    capsys.readouterr()
    assert main(["ik", str(bad)]) == 2
    assert "frame" in capsys.readouterr().err
    far = tmp_path / "far.json"
    far.write_text(json.dumps({"poses": [make_transform(np.eye(3), [9000, 0, 0]).tolist()]}))
    assert main(["ik", str(far)]) == 1
    assert main(["robots"]) == 0
