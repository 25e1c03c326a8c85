"""The control loop's batched steps (full advance, one IK pose, within the limits, clear of the
person) give the plan of the step-by-step loop, with the person check off and on; the chained IK
and the compiled FK give the answers of their one-call and pinocchio counterparts; the control
batch's small operations over the last axis give numpy's own floats."""

from __future__ import annotations

import logging
import re

import numpy as np
import pytest
from scenario import make_demos, moving_head_track

from headadapt_cli import adapt as adapt_module
from headadapt_cli.adapt import AdaptSettings, adapt
from headadapt_cli.geometry import dot_last, join_last, norm_last, stack_last
from headadapt_cli.headtrack import clean_head_track
from headadapt_cli.index import build_index
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.person import Person
from headadapt_cli.plan import FLAG_DENSIFIED, FLAG_KEEP_OUT, FLAG_LAGGING, FLAG_PHASE_HOLD
from headadapt_cli.safety import PersonCheck
from headadapt_cli.tasks import task_params


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics("left")


class _Lines(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def batched_and_stepwise(index, track, settings, kin, person: bool):
    """The run with batched steps (and its -vv line on the batches) and the same run step by
    step (batches of size 0), each with a person check of its own when ``person``."""
    def check():
        return PersonCheck(kin, settings.params, index, Person()) if person else None

    logger = logging.getLogger("headadapt_cli.adapt")
    lines, level = _Lines(), logger.level
    logger.addHandler(lines)
    logger.setLevel(logging.DEBUG)
    try:
        batched = adapt(index, track, settings, kin, person=check())
    finally:
        logger.removeHandler(lines)
        logger.setLevel(level)
    saved = adapt_module.FULL_RUN_FIRST
    adapt_module.FULL_RUN_FIRST = 0
    try:
        stepwise = adapt(index, track, settings, kin, person=check())
    finally:
        adapt_module.FULL_RUN_FIRST = saved
    said = [ln for ln in lines.lines if "batch(es) at the full advance" in ln]
    assert len(said) == 1
    return batched, stepwise, said[0]


@pytest.fixture(scope="module")
def moving(kin):
    """A run whose head moves quickly and jumps, so it holds the phase, lags and densifies in
    places; without the person check."""
    index = build_index(make_demos(kin, 2))
    t, T = moving_head_track(duration_s=4.0, rate_hz=20.0, shift=(0.10, -0.08, 0.06),
                             yaw_deg=25.0, move=(1.0, 1.4))
    T[int(2.5 * 20):, 0] += 0.05      # a jump of the head: the target moves 5 cm at once
    track = clean_head_track(t, T, "moving")
    params = task_params("book").replace(speed_fraction=0.3)
    return index, track, AdaptSettings(params=params)


@pytest.fixture(scope="module")
def runs(kin, moving):
    return batched_and_stepwise(*moving, kin, person=False)


@pytest.fixture(scope="module")
def lean(kin):
    """Simulated bottle demonstrations and the person leaning toward the arm during the
    approach, twice as far as the simulator's lean track: the arm comes at the head, the
    phase holds while it is in the way, and where the hold no longer helps (it lasted
    MAX_HOLD_STEPS) steps are flagged inside the keep-out."""
    from headadapt_cli.sim.session import (
        demonstration_sessions,
        session_demonstration,
        track_session,
    )

    demos = [session_demonstration(s, kin) for s in demonstration_sessions(kin, "bottle", 3, 0)]
    s = track_session(kin, "bottle", "lean", seed=2, duration_s=9.0)
    T = s.T_base_head.copy()
    T[:, :3] += T[:, :3] - T[:1, :3]
    return (build_index(demos), clean_head_track(s.head_t_s, T, "lean"),
            AdaptSettings(params=task_params("bottle")))


@pytest.fixture(scope="module")
def lean_runs(kin, lean):
    return {person: batched_and_stepwise(*lean, kin, person=person) for person in (False, True)}


def assert_same_plan(batched, stepwise):
    a, b = batched.plan, stepwise.plan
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
    assert batched.metrics["person"] == stepwise.metrics["person"]


def batches(line: str) -> tuple[int, int]:
    """Steps taken in batches and batches cut at the person, from the -vv line."""
    taken = re.match(r"(\d+) of \d+ control step\(s\)", line)
    cut = re.search(r"; (\d+) batch\(es\) cut", line)
    assert taken is not None
    return int(taken.group(1)), (-1 if cut is None else int(cut.group(1)))


def test_batched_steps_give_the_step_by_step_plan(runs):
    batched, stepwise, line = runs
    flags = np.bitwise_or.reduce(stepwise.plan.flags)
    # the run takes both paths: held, lagging and densified steps are stepwise in both
    assert flags & FLAG_PHASE_HOLD and flags & FLAG_LAGGING and flags & FLAG_DENSIFIED
    assert np.count_nonzero(stepwise.plan.flags == 0) > 20
    assert_same_plan(batched, stepwise)
    assert batches(line)[0] > 20 and "person" not in line


def test_batched_steps_with_the_person_check_where_it_holds(lean_runs):
    """With the person check on, the batches stop before a step that would enter the keep-out
    and that step goes one at a time (the hold, the keep-out flag): the plan, the holds, the
    flags and the person figures are the step-by-step loop's."""
    batched, stepwise, line = lean_runs[True]
    unchecked = lean_runs[False][1].plan
    assert_same_plan(batched, stepwise)
    flags = stepwise.plan.flags
    holds = np.count_nonzero(flags & FLAG_PHASE_HOLD)
    assert holds > np.count_nonzero(unchecked.flags & FLAG_PHASE_HOLD)   # held for the person
    assert np.count_nonzero(flags & FLAG_KEEP_OUT) > 0                  # held long enough
    assert stepwise.metrics["metrics"]["keep_out_violations"] > 0
    taken, cut = batches(line)
    assert taken > 50 and cut > 0


def test_batched_steps_without_the_person_check_on_the_lean_track(lean_runs):
    batched, stepwise, line = lean_runs[False]
    assert_same_plan(batched, stepwise)
    assert batches(line)[0] > 50 and stepwise.metrics["person"] == {"checked": False}
    assert not np.any(stepwise.plan.flags & FLAG_KEEP_OUT)


def test_batched_steps_with_the_person_check_where_it_never_holds(kin, moving, runs):
    """The default run: the person check on, the arm never near the keep-out: every batch is
    whole and the plan is the one without the check."""
    batched, stepwise, line = batched_and_stepwise(*moving, kin, person=True)
    assert_same_plan(batched, stepwise)
    taken, cut = batches(line)
    assert taken == batches(runs[2])[0] > 20 and cut == 0
    np.testing.assert_array_equal(batched.plan.flags, runs[0].plan.flags)
    np.testing.assert_allclose(batched.plan.q_arm_rad, runs[0].plan.q_arm_rad, rtol=0, atol=1e-12)
    assert batched.metrics["person"]["checked"] and not np.any(batched.plan.flags & FLAG_KEEP_OUT)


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



def test_last_axis_helpers_give_numpys_floats():
    rng = np.random.default_rng(5)
    for shape in ((7,), (60, 4), (10, 33, 3), (3, 1, 7)):
        a = rng.standard_normal(shape) * rng.uniform(0.01, 100.0, shape[:-1] + (1,))
        b = rng.standard_normal(shape)
        np.testing.assert_array_equal(dot_last(a, b), np.sum(a * b, axis=-1))
        np.testing.assert_array_equal(norm_last(a), np.linalg.norm(a, axis=-1))
        # strided views (a pose's quaternion) too
        np.testing.assert_array_equal(norm_last(a[..., 1:]), np.linalg.norm(a[..., 1:], axis=-1))
    x, y = rng.standard_normal((5, 1)), rng.standard_normal(4)
    parts = [x, y, x * y]
    np.testing.assert_array_equal(stack_last(parts),
                                  np.stack(np.broadcast_arrays(*parts), axis=-1))
    p, q = rng.standard_normal((2, 8, 3)), rng.standard_normal((8, 4))
    np.testing.assert_array_equal(join_last(p, q),
                                  np.concatenate([p, np.broadcast_to(q, (2, 8, 4))], axis=-1))
