"""Kinematics on the real Baxter URDF: FK against pinocchio's full model, IK round trips, tracking,
the posture pull, and bad URDFs."""

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headadapt_cli import geometry as g
from headadapt_cli.errors import InputError
from headadapt_cli.kinematics import (
    ArmKinematics,
    IKResult,
    _load_arm,
    camera_frame,
    default_urdf_path,
)
from headadapt_cli.model import ARM_JOINTS

ARMS = ("left", "right")


@pytest.fixture(scope="module")
def kin():
    return {arm: ArmKinematics(arm) for arm in ARMS}


@pytest.fixture(scope="module")
def full_model():
    model = pin.buildModelFromUrdf(str(default_urdf_path()))
    return model, model.createData()


def pose_errors(T_a, T_b):
    """Position [m] and rotation [rad] distance between poses (7,) or (N, 7)."""
    dp, dr = g.pose_distance(T_a, T_b)
    return np.max(dp), np.max(dr)


def smooth_joint_path(k, rng, n, amplitude=0.6):
    """A smooth joint curve (n, 7) well inside the limits."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    ph = rng.uniform(0.0, 2 * np.pi, (2, 7))
    half = 0.5 * (k.upper_rad - k.lower_rad)
    wave = 0.6 * np.sin(2 * np.pi * s + ph[0]) + 0.4 * np.sin(4 * np.pi * s + ph[1])
    return k.neutral_rad() + amplitude * half * wave


# --- model -----------------------------------------------------------------------------------

@pytest.mark.parametrize("arm", ARMS)
def test_model_limits_come_from_the_urdf(kin, full_model, arm):
    k = kin[arm]
    model, _ = full_model
    assert k.joint_names == ARM_JOINTS[arm]
    idx = [model.idx_qs[model.getJointId(n)] for n in k.joint_names]
    np.testing.assert_array_equal(k.lower_rad, model.lowerPositionLimit[idx])
    np.testing.assert_array_equal(k.upper_rad, model.upperPositionLimit[idx])
    np.testing.assert_array_equal(k.velocity_limit_rad_s, [1.5, 1.5, 1.5, 1.5, 4.0, 4.0, 4.0])


@pytest.mark.parametrize("arm", ARMS)
def test_fk_agrees_with_the_full_model(kin, full_model, arm):
    k = kin[arm]
    model, data = full_model
    rng = np.random.default_rng(3)
    Q = k.random_q(rng, 25)
    idx = [model.idx_qs[model.getJointId(n)] for n in k.joint_names]
    base = model.getFrameId("base")
    for frame in (f"{arm}_gripper", camera_frame(arm)):
        fid = model.getFrameId(frame)
        expected = []
        for q in Q:
            q_full = pin.neutral(model)
            q_full[idx] = q
            pin.forwardKinematics(model, data, q_full)
            pin.updateFramePlacements(model, data)
            M = data.oMf[base].actInv(data.oMf[fid])
            expected.append(g.matrix_to_pose(M.homogeneous))
        got = k.fk_batch(Q, frame)
        dp, dr = pose_errors(got, np.array(expected))
        assert dp < 1e-12 and dr < 1e-7
        np.testing.assert_allclose(k.fk(Q[0], frame), got[0])
    # the default frame is the tool, <arm>_gripper
    np.testing.assert_allclose(k.fk(Q[1]), k.fk(Q[1], f"{arm}_gripper"))


def test_arms_are_mirrored_and_cached(kin):
    q = kin["left"].neutral_rad()
    assert kin["left"].fk(q)[1] > 0.2 > -0.2 > kin["right"].fk(q)[1]
    hits = _load_arm.cache_info().hits
    again = ArmKinematics("left")
    assert _load_arm.cache_info().hits == hits + 1
    np.testing.assert_array_equal(again.fk(q), kin["left"].fk(q))


# --- IK round trips --------------------------------------------------------------------------

@pytest.mark.parametrize("arm", ARMS)
def test_cold_ik_round_trips(kin, arm):
    k = kin[arm]
    rng = np.random.default_rng(11)
    Q = k.random_q(rng, 60)
    T = k.fk_batch(Q)
    for i, target in enumerate(T):
        r = k.solve_cold(target, rng=np.random.default_rng(i))
        assert isinstance(r, IKResult) and r.ok, (i, r)
        assert np.all(r.q_rad >= k.lower_rad) and np.all(r.q_rad <= k.upper_rad)
        dp, dr = pose_errors(k.fk(r.q_rad), target)
        assert dp < 1e-3 and dr < 1e-2
        np.testing.assert_allclose([dp, dr], [r.pos_err_m, r.rot_err_rad], atol=1e-9)


unit = st.floats(0.0, 1.0, allow_nan=False)


@given(st.lists(unit, min_size=7, max_size=7), st.lists(st.floats(-0.15, 0.15), min_size=7,
                                                          max_size=7))
@settings(max_examples=60, deadline=None)
def test_warm_ik_round_trips_to_sub_millimetre(kin, u, offset):
    k = kin["left"]
    q = k.lower_rad + np.asarray(u) * (k.upper_rad - k.lower_rad)
    target = k.fk(q)
    r = k.solve(target, q + np.asarray(offset))
    assert r.ok, r
    dp, dr = pose_errors(k.fk(r.q_rad), target)
    np.testing.assert_allclose([dp, dr], [r.pos_err_m, r.rot_err_rad], atol=1e-9)
    assert np.all(r.q_rad >= k.lower_rad) and np.all(r.q_rad <= k.upper_rad)
    # where no joint is pinned at a limit the solve goes on past the tolerance; at a corner of
    # the joint box the clamped steps stall earlier, still within tolerance (checked above)
    if np.all(np.minimum(q - k.lower_rad, k.upper_rad - q) > 0.05):
        assert r.pos_err_m < 2e-5 and r.rot_err_rad < 2e-4


def test_a_solved_seed_stays_put(kin):
    k = kin["left"]
    q = k.random_q(np.random.default_rng(5))
    r = k.solve(k.fk(q), q)
    assert r.ok and r.iterations == 0
    np.testing.assert_array_equal(r.q_rad, q)


# --- tracking --------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tracking_a_smooth_path_has_no_jumps(kin, seed):
    k = kin["left"]
    rng = np.random.default_rng(seed)
    n = 500
    Q_demo = smooth_joint_path(k, rng, n)
    s = np.linspace(0.0, 1.0, n)[:, None]
    # the path to track leaves the demonstrated joints by up to 0.2 rad (a head that moved)
    Q_ref = Q_demo + 0.2 * np.sin(np.pi * s) * np.sin(6 * np.pi * s + rng.uniform(0, 6, 7))
    targets = k.fk_batch(Q_ref)
    Q, ok, pos_err, rot_err = k.solve_path(targets, Q_ref[0], Q_demo)
    assert ok.all()
    assert np.abs(np.diff(Q, axis=0)).max() < 0.2
    assert np.all(Q >= k.lower_rad) and np.all(Q <= k.upper_rad)
    dp, dr = pose_errors(k.fk_batch(Q), targets)
    assert dp < 1e-3 and dr < 1e-2
    np.testing.assert_allclose(np.max(pos_err), dp, atol=1e-9)


def test_tracker_matches_solve_path(kin):
    k = kin["right"]
    rng = np.random.default_rng(4)
    Q_ref = smooth_joint_path(k, rng, 120)
    targets = k.fk_batch(Q_ref)
    Q, ok, _, _ = k.solve_path(targets, Q_ref[0], Q_ref)
    tracker = k.tracker(Q_ref[0])
    for i, target in enumerate(targets):
        r = tracker.step(target, Q_ref[i])
        assert r.ok == ok[i]
        np.testing.assert_allclose(r.q_rad, Q[i], atol=1e-12)
    np.testing.assert_allclose(tracker.q_rad, Q[-1], atol=1e-12)


# --- posture ---------------------------------------------------------------------------------

def self_motion_partner(k, q, distance):
    """Another solution of the same tool pose, ``distance`` [rad] away along the self-motion."""
    target = k.fk(q)
    q_alt = q.copy()
    for _ in range(20):
        J = pin.computeFrameJacobian(k._model, k._data, q_alt, k._am.tool_id,
                                     pin.LOCAL_WORLD_ALIGNED)
        null = np.linalg.svd(J)[2][-1]
        if _ and null @ (q_alt - q) < 0:
            null = -null
        r = k.solve(target, q_alt + distance / 20 * null / np.abs(null).max())
        q_alt = r.q_rad
    assert r.ok
    return target, q_alt


def test_posture_picks_among_redundant_solutions(kin):
    k = kin["left"]
    rng = np.random.default_rng(8)
    q = k.neutral_rad() + 0.3 * rng.uniform(-1, 1, 7) * (k.upper_rad - k.lower_rad) / 2
    target, q_alt = self_motion_partner(k, q, 0.6)
    assert np.abs(q_alt - q).max() > 0.3
    # without a posture the least-norm step stays where it starts ...
    r = k.solve(target, q_alt)
    assert r.ok and np.abs(r.q_rad - q_alt).max() < 1e-6
    # ... with one it slides along the self-motion to the demonstrated posture, pose kept
    r = k.solve(target, q_alt, q)
    assert r.ok and r.pos_err_m < 2e-5 and np.abs(r.q_rad - q).max() < 0.02
    r = k.solve(target, q, q_alt)
    assert r.ok and np.abs(r.q_rad - q_alt).max() < 0.02
    # a posture off the self-motion manifold: the result is the closest solution, not the seed
    r_near = k.solve(target, q_alt, q + 0.05)
    assert r_near.ok
    assert np.linalg.norm(r_near.q_rad - q - 0.05) < np.linalg.norm(q_alt - q - 0.05)


def test_path_posture_change_is_followed_smoothly(kin):
    k = kin["left"]
    q = k.neutral_rad()
    target, q_alt = self_motion_partner(k, q, 0.6)
    n = 60
    postures = np.repeat(q_alt[None], n, axis=0)      # the posture jumps at once to q_alt
    Q, ok, _, _ = k.solve_path(np.repeat(target[None], n, axis=0), q, postures,
                               posture_step_rad=0.02)
    assert ok.all()
    # each waypoint adds at most 0.02 rad of pull to the half-continued last change: ≤ 0.04
    steps = np.abs(np.diff(np.vstack([q, Q]), axis=0)).max(axis=1)
    assert steps.max() <= 0.04 + 1e-3 and steps[0] <= 0.02 + 1e-3
    assert np.abs(Q[-1] - q_alt).max() < 0.05


# --- bad input -------------------------------------------------------------------------------

def test_unreachable_target_reports_its_residual(kin):
    k = kin["left"]
    q = k.neutral_rad()
    far = k.fk(q)
    far[:3] += [3.0, 0.0, 0.0]
    r = k.solve(far, q)
    assert not r.ok and r.pos_err_m > 1.5 and np.all(np.isfinite(r.q_rad))
    r = k.solve_cold(far, restarts=3)
    assert not r.ok and r.pos_err_m > 1.5
    targets = k.fk_batch(np.repeat(q[None], 5, axis=0))
    targets[2] = far
    Q, ok, pos_err, _ = k.solve_path(targets, q)
    assert ok.tolist() == [True, True, False, True, True]
    assert pos_err[2] > 1.5 and np.all(Q >= k.lower_rad) and np.all(Q <= k.upper_rad)


MINIMAL_URDF = """<?xml version="1.0"?>
<robot name="stub">
  <link name="base"/>
  <link name="head"/>
  <joint name="head_pan" type="revolute">
    <parent link="base"/><child link="head"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/>
  </joint>
</robot>
"""


def test_urdf_without_the_arm_is_refused(tmp_path):
    path = tmp_path / "stub.urdf"
    path.write_text(MINIMAL_URDF)
    with pytest.raises(InputError, match=r"stub\.urdf.*no left arm.*left_s0"):
        ArmKinematics("left", urdf=path)
    with pytest.raises(InputError, match="no middle arm"):
        ArmKinematics("middle")


def test_unreadable_urdfs_are_refused(tmp_path, capfd):
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name=")
    with pytest.raises(InputError, match=r"broken\.urdf: not a valid URDF"):
        ArmKinematics("left", urdf=broken)
    assert capfd.readouterr().err == ""          # the parser's own chatter is not shown
    with pytest.raises(InputError, match=r"missing\.urdf: cannot read URDF"):
        ArmKinematics("left", urdf=tmp_path / "missing.urdf")
    with pytest.raises(InputError, match="frame.*no_such_tool.*missing"):
        ArmKinematics("left", tool_frame="no_such_tool")
    with pytest.raises(InputError, match="frame left_hand_camera missing"):
        ArmKinematics("left").fk(np.zeros(7), "left_hand_camera")


def test_unknown_postures_mean_no_pull(kin):
    k = kin["left"]
    q = k.neutral_rad()
    target, q_alt = self_motion_partner(k, q, 0.4)
    r = k.solve(target, q_alt, np.full(7, np.nan))
    assert r.ok and np.abs(r.q_rad - q_alt).max() < 1e-6
    postures = np.repeat(q[None], 30, axis=0)
    postures[:15] = np.nan                  # the demonstration recorded no joints at first
    Q, ok, _, _ = k.solve_path(np.repeat(target[None], 30, axis=0), q_alt, postures)
    assert ok.all()
    assert np.abs(Q[14] - q_alt).max() < 0.05 < np.abs(Q[-1] - q_alt).max()
    with pytest.raises(ValueError, match="q_posture of shape"):
        k.solve_path(np.repeat(target[None], 30, axis=0), q_alt, postures[:3])


def test_bad_targets_and_seeds_are_refused(kin):
    k = kin["left"]
    q = k.neutral_rad()
    target = k.fk(q)
    bad = target.copy()
    bad[0] = np.nan
    with pytest.raises(ValueError, match="finite pose"):
        k.solve(bad, q)
    bad = target.copy()
    bad[3:] = 0.0
    with pytest.raises(ValueError, match="zero quaternion"):
        k.solve(bad, q)
    with pytest.raises(ValueError, match="finite joints"):
        k.solve(target, np.full(7, np.inf))
    with pytest.raises(ValueError, match="shape"):
        k.solve(target[:3], q)
    with pytest.raises(ValueError, match="shape"):
        k.solve(target, q, q[:3])
    # a quaternion not of unit length is normalised
    scaled = target.copy()
    scaled[3:] *= 3.0
    np.testing.assert_allclose(k.solve(scaled, q + 0.05).q_rad, k.solve(target, q + 0.05).q_rad,
                               atol=1e-12)
