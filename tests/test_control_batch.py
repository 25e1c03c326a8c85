"""The control loop's batched steps (full advance, one IK pose, within the limits) give the plan
of the step-by-step loop; the chained IK and the compiled FK give the answers of their one-call
and pinocchio counterparts."""

from __future__ import annotations

import numpy as np
import pytest
from scenario import make_demos, moving_head_track

from headadapt_cli import adapt as adapt_module
from headadapt_cli.adapt import AdaptSettings, adapt
from headadapt_cli.headtrack import clean_head_track
from headadapt_cli.index import build_index
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.plan import FLAG_DENSIFIED, FLAG_LAGGING, FLAG_PHASE_HOLD
from headadapt_cli.tasks import task_params


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics("left")


@pytest.fixture(scope="module")
def runs(kin):
    """One run with batched steps and the same run step by step (batches of size 0); the head
    moves quickly and jumps, so the run holds the phase, lags and densifies in places."""
    index = build_index(make_demos(kin, 2))
    t, T = moving_head_track(duration_s=4.0, rate_hz=20.0, shift=(0.10, -0.08, 0.06),
                             yaw_deg=25.0, move=(1.0, 1.4))
    T[int(2.5 * 20):, 0] += 0.05      # a jump of the head: the target moves 5 cm at once
    track = clean_head_track(t, T, "moving")
    params = task_params("book").replace(speed_fraction=0.3)
    settings = AdaptSettings(params=params)
    batched = adapt(index, track, settings, kin)
    saved = adapt_module.FULL_RUN_FIRST
    adapt_module.FULL_RUN_FIRST = 0
    try:
        stepwise = adapt(index, track, settings, kin)
    finally:
        adapt_module.FULL_RUN_FIRST = saved
    return batched, stepwise


def test_batched_steps_give_the_step_by_step_plan(runs):
    batched, stepwise = runs
    a, b = batched.plan, stepwise.plan
    flags = np.bitwise_or.reduce(b.flags)
    # the run takes both paths: held, lagging and densified steps are stepwise in both
    assert flags & FLAG_PHASE_HOLD and flags & FLAG_LAGGING and flags & FLAG_DENSIFIED
    assert np.count_nonzero(b.flags == 0) > 20
    assert len(a.t_s) == len(b.t_s) and a.completed == b.completed
    np.testing.assert_array_equal(a.flags, b.flags)
    np.testing.assert_array_equal(a.selected, b.selected)
    np.testing.assert_array_equal(a.inserted, b.inserted)
    for field in ("t_s", "phase", "q_arm_rad", "T_base_ee_target", "T_base_head", "tf",
                  "ik_pos_err_m", "gripper_pct"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=0, atol=1e-12,
                                   err_msg=field)
    np.testing.assert_allclose(batched.timed.q_rad, stepwise.timed.q_rad, rtol=0, atol=1e-12)
    assert batched.metrics["metrics"] == stepwise.metrics["metrics"]


def test_solve_chained_equals_solve_one_at_a_time(kin):
    rng = np.random.default_rng(3)
    q0 = kin.q_neutral_rad()
    Q_ref = q0 + np.cumsum(rng.normal(0.0, 0.02, (40, kin.n_joints)), axis=0)
    targets = kin.fk_batch(Q_ref)
    postures = Q_ref + rng.normal(0.0, 0.05, Q_ref.shape)
    postures[7] = np.nan                               # a step without a posture
    targets[20, :3] += [2.0, 0.0, 0.0]                 # one out of reach
    options = dict(pos_tol_m=1e-3, rot_tol_rad=0.01, posture_step_rad=0.004)
    chained = kin.solve_chained(targets, q0, postures, **options)
    q = q0
    for i, target in enumerate(targets):
        one = kin.solve(target, q, postures[i], **options)
        np.testing.assert_allclose(chained.q_rad[i], one.q_rad, rtol=0, atol=1e-12)
        assert chained.ok[i] == one.ok and chained.iterations[i] == one.iterations
        assert chained.pos_err_m[i] == pytest.approx(one.pos_err_m, abs=1e-12)
        assert chained.rot_err_rad[i] == pytest.approx(one.rot_err_rad, abs=1e-12)
        q = one.q_rad
    assert not chained.ok[20] and chained.ok.sum() >= 38
    with pytest.raises(ValueError, match="finite"):
        bad = targets.copy()
        bad[3, 0] = np.nan
        kin.solve_chained(bad, q0, postures, **options)


def test_compiled_fk_equals_pinocchio(kin):
    rng = np.random.default_rng(4)
    Q = kin.random_q(rng, 50)
    fresh = ArmKinematics("left")                      # no solver built yet: pinocchio's FK
    assert "_solver" not in fresh.__dict__
    T_pin = fresh.fk_batch(Q)
    kin.solve(kin.fk(Q[0]), Q[0])                      # the compiled solver is built
    T_chain = kin.fk_batch(Q)
    np.testing.assert_allclose(T_chain, T_pin, rtol=0, atol=1e-12)
    camera = kin.fk_batch(Q, frame=kin.hand_camera_frame)   # another frame: pinocchio's
    assert camera.shape == (50, 7) and not np.allclose(camera, T_chain)

