"""The compiled serial chain against pinocchio on every arm example-robot-data ships among the
supported ones (5 to 7 joints, continuous joints, any axis): FK, frame Jacobian, log3, and the
damped-least-squares solve on each."""

import numpy as np
import pinocchio as pin
import pytest

from headadapt_cli import chain as ch
from headadapt_cli.kinematics import ArmKinematics, default_urdf_path

#: arm -> (URDF below example-robot-data's robots/, tool frame)
ARMS = {
    "baxter": ("baxter_description/urdf/baxter.urdf", "left_gripper"),
    "jaco": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_hand_tcp"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef"),
    "so101": ("so_arm_description/urdf/so101.urdf", "gripper_frame_link"),
}
#: the joint count of each arm's chain to its tool
DOF = {"baxter": 7, "jaco": 6, "panda": 7, "ur5": 6, "xarm7": 7, "so101": 5}


def reduced(name):
    """The arm's URDF reduced to the joints from the root to its tool frame."""
    urdf, tool = ARMS[name]
    full = pin.buildModelFromUrdf(str(default_urdf_path().parents[2] / urdf))
    on_path = set()
    jid = full.frames[full.getFrameId(tool)].parentJoint
    while jid > 0:
        on_path.add(jid)
        jid = full.parents[jid]
    lock = [j for j in range(1, full.njoints) if j not in on_path]
    model = pin.buildReducedModel(full, lock, pin.neutral(full))
    return model, model.getFrameId(tool)


def pin_q(model, q):
    """Angles (nv,) → pinocchio's configuration (nq,) (cos, sin for continuous joints)."""
    out = np.empty(model.nq)
    for jid in range(1, model.njoints):
        iq, iv = model.idx_qs[jid], model.idx_vs[jid]
        out[iq:iq + model.nqs[jid]] = ([np.cos(q[iv]), np.sin(q[iv])] if model.nqs[jid] == 2
                                       else q[iv])
    return out


def limits(model, chain):
    """The joint limits (nv,) in angle form: ±inf for continuous joints."""
    lo, hi = np.empty(model.nv), np.empty(model.nv)
    for jid in range(1, model.njoints):
        iq, iv = model.idx_qs[jid], model.idx_vs[jid]
        lo[iv], hi[iv] = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
    lo[chain.continuous], hi[chain.continuous] = -np.inf, np.inf
    return lo, hi


@pytest.fixture(scope="module")
def constants():
    """The solver constants of :mod:`headadapt_cli.kinematics`."""
    return ArmKinematics("left")._solver._constants


@pytest.fixture(scope="module")
def arms():
    out = {}
    for name in ARMS:
        model, fid = reduced(name)
        chain = ch.chain_from_model(model, fid)
        out[name] = (model, fid, chain, *limits(model, chain))
    return out


def random_q(rng, lo, hi, n):
    return rng.uniform(np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi),
                       (n, len(lo)))


@pytest.mark.parametrize("name", ARMS)
def test_fk_and_jacobian_agree_with_pinocchio(arms, constants, name):
    model, fid, chain, lo, hi = arms[name]
    assert chain.n_dof == len(chain.column) == DOF[name]
    assert chain.continuous.sum() == (3 if name == "jaco" else 0)
    data = model.createData()
    Q = random_q(np.random.default_rng(0), lo - 1.0, hi + 1.0, 40)   # also outside the limits
    R, p, J = ch.ChainSolver(chain, lo, hi, constants).fk_jacobian(Q)
    for i, q in enumerate(Q):
        J_pin = pin.computeFrameJacobian(model, data, pin_q(model, q), fid,
                                         pin.LOCAL_WORLD_ALIGNED)
        M = pin.updateFramePlacement(model, data, fid)
        np.testing.assert_allclose(p[i], M.translation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(R[i], M.rotation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(J[i], J_pin, rtol=0, atol=1e-12)
    R2, p2 = ch.ChainSolver(chain, lo, hi, constants).fk(Q)
    np.testing.assert_allclose(R2, R, rtol=0, atol=1e-15)
    np.testing.assert_allclose(p2, p, rtol=0, atol=1e-15)


@pytest.mark.parametrize("name", ARMS)
def test_every_joint_frame_agrees_with_pinocchio(arms, name):
    """fk_frames: each joint's frame (the person check's link placements) is pinocchio's oMi."""
    model, fid, chain, lo, hi = arms[name]
    data = model.createData()
    Q = random_q(np.random.default_rng(1), lo - 1.0, hi + 1.0, 20)
    root = np.eye(4)[:3]
    F = ch.fk_frames(chain.placement, chain.axis, chain.prismatic, chain.column, root, Q)
    assert F.shape == (len(Q), model.njoints - 1, 3, 4)
    for i, q in enumerate(Q):
        pin.forwardKinematics(model, data, pin_q(model, q))
        for k in range(model.njoints - 1):
            np.testing.assert_allclose(F[i, k], data.oMi[k + 1].homogeneous[:3], rtol=0,
                                       atol=1e-12)
    # the root placed elsewhere: every frame moves with it
    T = np.eye(4)
    T[:3, :3] = pin.rpy.rpyToMatrix(0.3, -0.2, 1.0)
    T[:3, 3] = (0.1, -0.5, 0.9)
    F2 = ch.fk_frames(chain.placement, chain.axis, chain.prismatic, chain.column, T[:3], Q)
    H = np.concatenate([F, np.broadcast_to([0.0, 0, 0, 1], F.shape[:2] + (1, 4))], axis=2)
    np.testing.assert_allclose(F2, (T @ H)[:, :, :3], rtol=0, atol=1e-12)


def test_log3_agrees_with_pinocchio_up_to_a_half_turn():
    rng = np.random.default_rng(1)
    out = np.empty(3)
    angles = np.concatenate([rng.uniform(0, np.pi, 300), [0.0, 1e-9, 1e-4],
                             np.pi - 10.0 ** -rng.uniform(1, 10, 60)])
    for angle in angles:
        axis = rng.normal(size=3)
        w = angle * axis / np.linalg.norm(axis)
        ch.log3(pin.exp3(w), out)
        np.testing.assert_allclose(out, pin.log3(pin.exp3(w)), rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ARMS)
def test_the_solve_reaches_poses_of_every_arm(arms, constants, name):
    model, fid, chain, lo, hi = arms[name]
    # a 5-joint arm cannot hold every orientation: position exactly, orientation weighted
    weights = np.array([1, 1, 1, 0.1, 0.1, 0.1]) if chain.n_dof < 6 else None
    solver = ch.ChainSolver(chain, lo, hi, constants, weights)
    rng = np.random.default_rng(2)
    Q = random_q(rng, lo, hi, 30)
    R, p = solver.fk(Q)
    solved = 0
    for i in range(len(Q)):
        seed = np.clip(Q[i] + rng.uniform(-0.3, 0.3, chain.n_dof), lo, hi)
        q, pe, re, _ = solver.newton(seed, p[i], R[i], None, 100, 1e-3, 1e-2, 0.0, False)
        assert np.all((q >= lo) & (q <= hi))
        R_q, p_q = solver.fk(q[None])
        assert np.linalg.norm(p_q[0] - p[i]) == pytest.approx(pe, abs=1e-9)
        solved += pe <= 1e-3 and re <= 1e-2
    # from a seed 0.3 rad off, damped least squares reaches nearly all (a joint limit in the
    # way, or the weighted orientation of the 5-joint arm, may hold one back)
    assert solved >= 27, solved


def test_the_posture_moves_a_redundant_arm_along_its_self_motion(arms, constants):
    model, fid, chain, lo, hi = arms["panda"]
    solver = ch.ChainSolver(chain, lo, hi, constants)
    rng = np.random.default_rng(3)
    q = 0.5 * (lo + hi) + 0.2 * rng.uniform(-1, 1, 7) * (hi - lo) / 2
    R, p, J = solver.fk_jacobian(q[None])
    null = np.linalg.svd(J[0])[2][-1]                 # the self-motion direction at q
    posture = q + 0.3 * null / np.abs(null).max()
    free, pe0, _, _ = solver.newton(q, p[0], R[0], None, 100, 1e-3, 1e-2, 0.0, False)
    pulled, pe, re, _ = solver.newton(q, p[0], R[0], posture, 100, 1e-3, 1e-2, np.inf, False)
    assert np.abs(free - q).max() < 1e-12 and pe0 < 1e-12   # solved: no step without a pull
    assert pe < 2e-5 and re < 2e-4
    assert np.linalg.norm(pulled - posture) < 0.3 * np.linalg.norm(q - posture)


def test_a_chain_refuses_joints_it_cannot_move():
    model = pin.buildModelFromUrdf(str(default_urdf_path()))
    free_flyer = pin.buildModelFromUrdf(str(default_urdf_path()), pin.JointModelFreeFlyer())
    ch.chain_from_model(model, model.getFrameId("left_gripper"))
    with pytest.raises(ValueError, match="root_joint is a JointModelFreeFlyer"):
        ch.chain_from_model(free_flyer, free_flyer.getFrameId("left_gripper"))
