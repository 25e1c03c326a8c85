"""Session mode: the person's head surface fused from a session's frames, the second pass that
fits every frame to it, and logs with two people (real bag files, the real command)."""

from dataclasses import replace

import numpy as np
import pytest
from entry import run
from test_headpose_log import write_log

from headadapt_cli.geometry import matrix_to_quat, quat_mean, quat_to_matrix, rotation_distance
from headadapt_cli.headpose.estimate import estimate_frame
from headadapt_cli.headpose.frames import rotvec_to_matrix
from headadapt_cli.headpose.modelio import load_model
from headadapt_cli.headpose.session import (
    SessionParams,
    build_surface,
    depth_noise_m,
    fit_surfaces,
    register,
    session_poses,
    shape_model_frame,
)
from headadapt_cli.headpose.simshape import head_distance
from headadapt_cli.headpose.trainset import FrameSpec, render_frames
from headadapt_cli.headtrack import read_head_track
from headadapt_cli.sim.person import subject_shapes

SEED, PER_PERSON = 77, 12


@pytest.fixture(scope="module")
def two_people():
    """12 frames of one subject, then 12 of another; first-pass estimates with their points."""
    model = load_model()
    frames = list(render_frames(FrameSpec(2 * PER_PERSON, SEED, n_subjects=2)))
    frames = frames[0::2] + frames[1::2]
    ests = [estimate_frame(model, f.depth_m, f.intrinsics, keep_points=True) for f in frames]
    return frames, ests


def _rot_err_deg(est, fr):
    return float(np.degrees(rotation_distance(est.T_cam_head[3:], fr.T_cam_head[3:])))


def test_the_surface_of_one_person_lies_on_that_persons_head(two_people):
    frames, ests = two_people
    a = [(f, e) for f, e in zip(frames[:PER_PERSON], ests[:PER_PERSON]) if e.refined]
    assert len(a) >= 10
    surface = build_surface([e for _, e in a], SessionParams())
    assert surface is not None and len(surface.points_m) > 500
    # the surface's head frame is the mean of the first-pass frames: bring it into the true one
    # with the mean of the frames' (true head ← estimated head) transforms
    rel_R, rel_t = [], []
    for f, e in a:
        Rt, Re = quat_to_matrix(f.T_cam_head[3:]), quat_to_matrix(e.T_cam_head[3:])
        rel_R.append(Rt.T @ Re)
        rel_t.append(Rt.T @ (e.T_cam_head[:3] - f.T_cam_head[:3]))
    q = matrix_to_quat(np.array(rel_R))
    q = (q * np.sign(q @ q[0])[:, None]).mean(0)
    R = quat_to_matrix(q / np.linalg.norm(q))
    pts = surface.points_m @ R.T + np.mean(rel_t, axis=0)
    subject = subject_shapes(2, SEED)[0]
    d_mm = 1000 * np.abs(head_distance(subject, pts))
    near = d_mm < 19.0                        # the head's own points (not the neck, clipped)
    assert near.mean() > 0.75
    assert np.median(d_mm[near]) < 2.0


def test_the_second_pass_mends_a_perturbed_first_pass(two_people):
    frames, ests = two_people
    fr, es = frames[:PER_PERSON], list(ests[:PER_PERSON])
    rng = np.random.default_rng(5)
    bad = [1, 4, 7, 10]
    before = []
    for k in bad:
        axis = rng.normal(size=3)
        turn = rotvec_to_matrix(np.radians(8.0) * axis / np.linalg.norm(axis))
        T = es[k].T_cam_head.copy()
        T[3:] = matrix_to_quat(quat_to_matrix(T[3:]) @ turn)
        T[:3] += rng.normal(0.0, 0.006, 3)
        # not confident: the surface is built from the other frames alone
        es[k] = replace(es[k], T_cam_head=T, fit_rms_m=1.0)
        before.append(_rot_err_deg(es[k], fr[k]))
    out, counts = session_poses(es)
    after = [_rot_err_deg(out[k], fr[k]) for k in bad]
    assert counts["segments"] == 1 and counts["refitted"] >= len(bad)
    assert min(before) > 5.0
    # (frame 10 looks down 59°: the crown's surface barely holds the rotation, it stays off)
    assert np.median(after) < 2.0 and np.mean(after) < 0.5 * np.mean(before)
    centre_mm = [1000 * np.linalg.norm(out[k].T_cam_head[:3] - fr[k].T_cam_head[:3]) for k in bad]
    assert np.median(centre_mm) < 5.0


def _turned(ests, rng, lo_deg=10.0, hi_deg=15.0):
    """``ests`` with their rotations turned 10-15° about random axes, the turns' mean removed."""
    v = rng.normal(size=(len(ests), 3))
    v *= np.radians(rng.uniform(lo_deg, hi_deg, len(ests)))[:, None] / np.linalg.norm(
        v, axis=1, keepdims=True)
    v -= v.mean(0)
    out = []
    for e, r in zip(ests, v):
        T = e.T_cam_head.copy()
        T[3:] = matrix_to_quat(quat_to_matrix(T[3:]) @ rotvec_to_matrix(r))
        out.append(replace(e, T_cam_head=T))
    return out


def test_registration_brings_frames_turned_at_random_together_in_their_mean_head_frame(
        two_people):
    frames, ests = two_people
    fr = frames[:PER_PERSON]
    es = _turned(ests[:PER_PERSON], np.random.default_rng(0))
    params = SessionParams()
    assert all(e.fit_rms_m <= params.confident_rms_m for e in es)    # all confident
    before = [_rot_err_deg(e, f) for e, f in zip(es, fr)]
    reg, surface = register(es, params)
    after = [_rot_err_deg(e, f) for e, f in zip(reg, fr)]
    assert surface is not None and np.median(before) > 10.0
    assert np.median(after) < 5.0 and np.median(after) < 0.4 * np.median(before)
    # anchored: the frames' mean rotation error stays near the identity (no common drift; over
    # ten draws of the turns it is 1.4-3.2°, and 1.2-3.6° with the first pass's earlier
    # candidate counts: a limit of 2.5° held for this draw by chance)
    R_err = np.einsum("nji,njk->nik", quat_to_matrix(np.array([f.T_cam_head[3:] for f in fr])),
                      quat_to_matrix(np.array([e.T_cam_head[3:] for e in reg])))
    mean = quat_mean(matrix_to_quat(R_err), np.ones(len(fr)))
    assert np.degrees(rotation_distance(mean, np.array([0.0, 0.0, 0.0, 1.0]))) < 4.0
    out, counts = session_poses(es)
    final = [_rot_err_deg(e, f) for e, f in zip(out, fr)]
    assert counts["segments"] == 1 and counts["refitted"] >= PER_PERSON - 1
    # without the shape model the common drift stays in every frame: over ten draws of the
    # turns the median is 2.6-4.3° (2.5-4.8° with the first pass's denser second search)
    assert np.median(final) < 5.0 and np.mean(final) < 0.5 * np.mean(before)


def test_the_shape_model_fitted_to_the_surface_takes_out_an_error_all_frames_share(two_people):
    frames, ests = two_people
    fr = frames[:PER_PERSON]
    turn = rotvec_to_matrix(np.radians(8.0) * np.array([0.0, 0.6, 0.8]))    # pitch and yaw
    es = [replace(e, T_cam_head=np.concatenate([e.T_cam_head[:3], matrix_to_quat(
        quat_to_matrix(e.T_cam_head[3:]) @ turn)])) for e in ests[:PER_PERSON]]
    before = [_rot_err_deg(e, f) for e, f in zip(es, fr)]
    assert np.median(before) > 7.0
    params, model = SessionParams(), load_model()
    # the mean of the first pass keeps an error every frame shares; the shape model fitted to
    # the whole surface does not
    alone = [_rot_err_deg(e, f) for e, f in zip(register(es, params)[0], fr)]
    assert np.median(alone) > 6.0
    reg = register(es, params, model)[0]
    assert np.median([_rot_err_deg(e, f) for e, f in zip(reg, fr)]) < 3.5
    out, counts = session_poses(es, params, model)
    final = [_rot_err_deg(e, f) for e, f in zip(out, fr)]
    assert counts["refitted"] >= PER_PERSON - 1
    assert np.median(final) < 3.5 and np.median(final) < 0.5 * np.median(before)
    # a fit that would turn the head frame too far is not taken
    strict = register(es, replace(params, shape_anchor_max_deg=0.1), model)[0]
    assert np.median([_rot_err_deg(e, f) for e, f in zip(strict, fr)]) == pytest.approx(
        np.median(alone), abs=1e-6)


def test_the_shape_model_frame_of_a_surface_moves_with_the_head_frame_it_was_fused_in(two_people):
    """The bench's head-frame floor: the shape model fitted to a person's points placed at the
    true poses (``G0``); fused in a head frame turned and shifted by ``H``, the fit finds the
    same model frame (``H·G' = G0``)."""
    frames, ests = two_people
    fr, es = frames[:PER_PERSON], ests[:PER_PERSON]
    model, params = load_model(), SessionParams()
    truth = [replace(e, T_cam_head=np.asarray(f.T_cam_head, float)) for e, f in zip(es, fr)]
    G0 = shape_model_frame(truth, model, params)
    assert G0 is not None
    # on the generator's own head the fitted model's frame is near the true one
    assert np.degrees(rotation_distance(G0[3:], np.array([0.0, 0.0, 0.0, 1.0]))) < 3.0
    RH = rotvec_to_matrix(np.radians(9.0) * np.array([0.0, 0.8, 0.6]))
    tH = np.array([0.004, -0.002, 0.003])
    moved = [replace(e, T_cam_head=np.concatenate([
        e.T_cam_head[:3] + quat_to_matrix(e.T_cam_head[3:]) @ tH,
        matrix_to_quat(quat_to_matrix(e.T_cam_head[3:]) @ RH)])) for e in truth]
    G1 = shape_model_frame(moved, model, params)
    assert G1 is not None
    R1 = quat_to_matrix(G1[3:])
    R_back, t_back = RH @ R1, tH + RH @ G1[:3]
    assert np.degrees(rotation_distance(matrix_to_quat(R_back), G0[3:])) < 1.0
    assert np.linalg.norm(t_back - G0[:3]) < 0.002
    # and the turn itself is seen: the fit in the moved frame is about 9° from the identity
    assert abs(np.degrees(rotation_distance(G1[3:], np.array([0.0, 0.0, 0.0, 1.0]))) - 9.0) < 3.0


def test_two_people_give_two_surfaces(two_people):
    frames, ests = two_people
    out, counts = session_poses(ests)
    assert counts["segments"] == 2
    _, counts_one = session_poses(ests[:PER_PERSON])
    assert counts_one["segments"] == 1
    err = [_rot_err_deg(e, f) for e, f in zip(out, frames) if e.found]
    assert len(err) >= 2 * PER_PERSON - 2 and np.median(err) < 3.0


def test_estimate_head_splits_a_log_of_two_people_and_single_pass_keeps_each_frame_alone(
        two_people, tmp_path, capsys):
    frames, _ = two_people
    bag = write_log(tmp_path / "two.bag", "ros1-bag", frames)
    code, out, err = run(capsys, "estimate-head", bag, "-o", tmp_path / "head.csv")
    assert code == 0, err
    assert "session mode:" in out and "2 segment(s)" in out
    track = read_head_track(tmp_path / "head_cam.csv")
    found = np.isfinite(track.T_base_head).all(1)
    assert len(track.t_s) == len(frames) and found.sum() >= len(frames) - 2
    few = write_log(tmp_path / "few.bag", "ros1-bag", frames[:3])
    code, out, err = run(capsys, "estimate-head", few, "-o", tmp_path / "single.csv",
                         "--single-pass")
    assert code == 0, err
    assert "session mode" not in out and (tmp_path / "single_cam.csv").exists()


def test_frames_fitted_side_by_side_end_where_each_fitted_alone_ends(two_people):
    frames, ests = two_people
    params = SessionParams()
    es = [e for e in ests[:PER_PERSON] if e.refined]
    surface = build_surface(es, params)
    assert surface is not None
    rng = np.random.default_rng(3)
    pts, starts = [], []
    for e in es:                        # starts a few degrees and millimetres off
        T = e.T_cam_head.copy()
        T[3:] = matrix_to_quat(quat_to_matrix(T[3:]) @ rotvec_to_matrix(rng.normal(0, 0.05, 3)))
        T[:3] += rng.normal(0.0, 0.003, 3)
        pts.append(e.points_cam_m)
        starts.append(T)
    pts.append(es[0].points_cam_m[:4])  # too few points to pair: no fit
    starts.append(es[0].T_cam_head)
    together = fit_surfaces(surface, pts, np.array(starts), params)
    assert len(together) == len(pts)
    for p, T, f in zip(pts[:-1], starts, together):
        alone = fit_surfaces(surface, [p], T[None], params)[0]
        assert np.isfinite(f.rms_m) and f.inliers > 0.6
        assert np.degrees(rotation_distance(f.T_cam_head[3:], alone.T_cam_head[3:])) < 1e-6
        assert np.allclose(f.T_cam_head[:3], alone.T_cam_head[:3], atol=1e-9)
        assert f.rms_m == pytest.approx(alone.rms_m, rel=1e-9)
        assert f.cost == pytest.approx(alone.cost, rel=1e-9)
    assert together[-1].rms_m == np.inf and together[-1].inliers == 0.0
    # fitted to the surface, the frames come back near their first-pass poses
    back = [np.degrees(rotation_distance(f.T_cam_head[3:], e.T_cam_head[3:]))
            for f, e in zip(together, es)]
    assert np.median(back) < 1.5


def test_a_surface_pairs_each_point_with_the_surface_point_nearest_its_cell(two_people):
    """The lookup grid (filled as cells are first looked up) gives each head-frame point the
    surface point nearest its cell's centre within reach, the same when looked up again; the
    grid-free surface the surface point nearest the point itself."""
    from scipy.spatial import cKDTree

    _, ests = two_people
    params = SessionParams()
    es = [e for e in ests[:PER_PERSON] if e.refined]
    surface = build_surface(es, params)
    rng = np.random.default_rng(4)
    q = surface.points_m[rng.integers(0, len(surface.points_m), (3, 50))] \
        + rng.normal(0.0, 0.01, (3, 50, 3))
    q[0, 0] = surface.origin_m - 0.05            # outside the grid
    counts = np.array([50, 30, 0])
    j = surface.pairs(q, counts)
    cell = np.floor((q - surface.origin_m) / surface.cell_m)
    centre = surface.origin_m + (cell + 0.5) * surface.cell_m
    d, near = cKDTree(surface.points_m).query(centre, distance_upper_bound=params.max_pair_m
                                             + params.lookup_cell_m)
    want = np.where(np.isfinite(d), near, -1)
    want[0, 0] = -1
    want[1, 30:] = want[2] = -1
    assert np.array_equal(j, want)
    assert (j >= 0).sum() > 40
    assert np.array_equal(surface.pairs(q, counts), want)
    free = build_surface(es, params, grid=False)
    d, near = cKDTree(free.points_m).query(q, distance_upper_bound=params.max_pair_m)
    want = np.where(np.isfinite(d), near, -1)
    want[1, 30:] = want[2] = -1
    assert np.array_equal(free.pairs(q, counts), want)


def test_frames_refused_for_a_loose_fit_are_found_on_the_persons_surface(two_people):
    """Frames whose heads fit the shape model too loosely (here: the fit's limit set below
    what they reach) keep their points and fitted pose; the session fits them to the person's
    surface and gives them their poses back, near the truth."""
    frames, ests = two_people
    fr, es = frames[:PER_PERSON], list(ests[:PER_PERSON])
    strict = load_model().with_settings(refine_max_cost=0.0, refine_cost_per_vote=0.0)
    loose = [2, 6, 9]
    for k in loose:
        alone = estimate_frame(strict, fr[k].depth_m, fr[k].intrinsics)
        kept = estimate_frame(strict, fr[k].depth_m, fr[k].intrinsics, keep_points=True)
        assert not kept.found and kept.reason == alone.reason and "does not fit" in kept.reason
        assert alone.T_cam_head_refused is None and kept.T_cam_head_refused is not None
        es[k] = kept
    out, counts = session_poses(es, model=load_model())
    assert counts["recovered"] == len(loose)
    for k in loose:
        assert out[k].found and out[k].reason is None and out[k].T_cam_head_refused is None
        assert _rot_err_deg(out[k], fr[k]) < 4.0
        assert 1000 * np.linalg.norm(out[k].T_cam_head[:3] - fr[k].T_cam_head[:3]) < 8.0
    # without its surface (too few confident frames) nothing is found
    few = [e if k in loose or k < 3 else replace(e, fit_rms_m=1.0) for k, e in enumerate(es)]
    out, counts = session_poses(few)
    assert counts["recovered"] == 0 and not any(out[k].found for k in loose)


def test_a_person_with_too_few_confident_frames_is_found_on_the_surface_of_its_refused_fits(
        two_people):
    """A head the shape model fits loosely in most frames (here: 8 of 12 refused for a fit
    limit set below what they reach) leaves too few confident frames for a surface of their
    own; the surface built from every frame with a fitted pose finds the refused ones near the
    truth. With fewer confident frames than the bootstrap needs, nothing is found."""
    frames, ests = two_people
    fr, es = frames[:PER_PERSON], list(ests[:PER_PERSON])
    strict = load_model().with_settings(refine_max_cost=0.0, refine_cost_per_vote=0.0)
    params = SessionParams()
    refused = [k for k in range(PER_PERSON) if k % 3 != 0]
    for k in refused:
        es[k] = estimate_frame(strict, fr[k].depth_m, fr[k].intrinsics, keep_points=True)
        assert not es[k].found and es[k].T_cam_head_refused is not None
    n_conf = sum(e.found and e.fit_rms_m <= params.confident_rms_m for e in es)
    assert params.min_confident_frames_to_bootstrap <= n_conf < params.min_confident
    out, counts = session_poses(es, params, model=load_model())
    assert counts["bootstrapped"] == 1 and counts["recovered"] == len(refused)
    assert all(out[k].found for k in refused)
    assert np.median([_rot_err_deg(out[k], fr[k]) for k in refused]) < 4.0
    # the same poses as the session of the same frames all found by the first pass
    full, c_full = session_poses(ests[:PER_PERSON], params, model=load_model())
    assert c_full["bootstrapped"] == 0
    for k in refused:
        assert np.degrees(rotation_distance(out[k].T_cam_head[3:], full[k].T_cam_head[3:])) < 1.0
        assert 1000 * np.linalg.norm(out[k].T_cam_head[:3] - full[k].T_cam_head[:3]) < 1.0
    out, counts = session_poses(es, replace(params, min_confident_frames_to_bootstrap=n_conf + 1),
                                model=load_model())
    assert counts["bootstrapped"] == 0 and counts["recovered"] == 0
    assert not any(out[k].found for k in refused)


def test_frames_refused_for_their_surroundings_are_found_and_checked_again(two_people):
    """Frames refused at their fitted pose for their surroundings (here: a body asked for that
    no frame can show) keep their points, pose and coarse depth cells; the session finds them
    on the person's surface near the truth when the checks pass there, and not when they fail
    again at the pose it found (the same impossible body asked of the session's model)."""
    frames, ests = two_people
    fr, es = frames[:PER_PERSON], list(ests[:PER_PERSON])
    model = load_model()
    strict = model.with_settings(min_body_support=1.01)
    refused = [2, 6, 9]
    for k in refused:
        alone = estimate_frame(strict, fr[k].depth_m, fr[k].intrinsics)
        kept = estimate_frame(strict, fr[k].depth_m, fr[k].intrinsics, keep_points=True)
        assert not alone.found and "no body below it" in alone.reason
        assert alone.T_cam_head_refused is None and alone.cells_m is None
        assert not kept.found and kept.reason == alone.reason
        assert kept.T_cam_head_refused is not None and kept.cells_m is not None
        es[k] = kept
    out, counts = session_poses(es, model=model)
    assert counts["recovered"] == len(refused) and counts["refused_surroundings"] == 0
    for k in refused:
        assert out[k].found and out[k].reason is None and out[k].cells_m is None
        assert _rot_err_deg(out[k], fr[k]) < 4.0
        assert 1000 * np.linalg.norm(out[k].T_cam_head[:3] - fr[k].T_cam_head[:3]) < 8.0
    out, counts = session_poses(es, model=strict)
    assert counts["recovered"] == 0 and counts["refused_surroundings"] == len(refused)
    assert not any(out[k].found for k in refused)


def test_an_object_refused_for_its_body_is_found_in_no_session(two_people):
    """A head-sized object with no body below it (seed 7272, as in the first-pass test),
    refused for a loose fit too: it is kept for the session, but put into a person's session
    it gets no pose there; and a head frame carrying the object's depth cells (its points fit
    the person's surface, its surroundings show no body) is refused when checked again."""
    from headadapt_cli.headpose.widen import Widening

    w = Widening(fraction=1.0, camera_probs=(1.0, 0.0, 0.0), occlusion_prob=0.0)
    obj = next(render_frames(FrameSpec(200, 7272, n_subjects=6, empty_fraction=1.0, widening=w),
                             range(2, 3)))
    model = load_model()
    strict = model.with_settings(refine_max_cost=0.0, refine_cost_per_vote=0.0)
    est = estimate_frame(strict, obj.depth_m, obj.intrinsics, keep_points=True)
    assert not est.found and "does not fit" in est.reason
    assert est.T_cam_head_refused is not None and est.cells_m is not None
    frames, ests = two_people
    fr, es = frames[:PER_PERSON], list(ests[:PER_PERSON])
    out, _ = session_poses(es[:6] + [est] + es[6:], model=model)
    assert not out[6].found and out[6].reason == est.reason
    # a loosely fitted head frame (found on the surface, as in the test above) given the
    # object's cells instead of its own
    head = estimate_frame(strict, fr[4].depth_m, fr[4].intrinsics, keep_points=True)
    assert "does not fit" in head.reason and head.cells_m is not None
    es[4] = head
    out, counts = session_poses(es, model=model)
    assert out[4].found and counts["refused_surroundings"] == 0
    obj_cells = est.cells_m
    T = est.T_cam_head_refused
    # the head's points moved onto the object, the pose with them: only the cells tell
    shift = T[:3] - head.T_cam_head_refused[:3]
    es[4] = replace(head, cells_m=obj_cells, T_cam_head_refused=np.concatenate(
        [head.T_cam_head_refused[:3] + shift, head.T_cam_head_refused[3:]]),
        points_cam_m=(head.points_cam_m + shift).astype(np.float32),
        T_alternatives=None)
    out, counts = session_poses(es, model=model)
    assert not out[4].found and counts["refused_surroundings"] == 1


def test_frames_refused_for_too_few_votes_are_found_on_the_persons_surface(two_people):
    """A head with fewer votes than ``min_votes`` (here: the limit set just above what each
    frame has) but at least ``session_min_votes`` is fitted and kept for the session, refused
    with the first pass's reason; the session finds it on the person's surface, near the
    truth. Below ``session_min_votes`` nothing is kept."""
    frames, ests = two_people
    fr, es = frames[:PER_PERSON], list(ests[:PER_PERSON])
    model = load_model()
    few = [1, 5, 9]
    for k in few:
        strict = model.with_settings(min_votes=es[k].n_votes + 1)
        alone = estimate_frame(strict, fr[k].depth_m, fr[k].intrinsics)
        kept = estimate_frame(strict, fr[k].depth_m, fr[k].intrinsics, keep_points=True)
        assert not alone.found and "too few head votes" in alone.reason
        assert not kept.found and kept.reason == alone.reason
        assert alone.T_cam_head_refused is None and kept.T_cam_head_refused is not None
        assert kept.points_cam_m is not None
        none = estimate_frame(strict.with_settings(session_min_votes=es[k].n_votes + 1),
                              fr[k].depth_m, fr[k].intrinsics, keep_points=True)
        assert none.reason == alone.reason and none.T_cam_head_refused is None
        assert none.points_cam_m is None
        es[k] = kept
    out, counts = session_poses(es, model=model)
    assert counts["recovered"] == len(few)
    for k in few:
        assert out[k].found and out[k].reason is None and out[k].T_cam_head_refused is None
        assert _rot_err_deg(out[k], fr[k]) < 4.0
        assert 1000 * np.linalg.norm(out[k].T_cam_head[:3] - fr[k].T_cam_head[:3]) < 8.0


def test_the_first_pass_candidates_set_right_a_frame_whose_first_pass_chose_wrong(two_people):
    """A frame whose first pass chose a wrong candidate (here: its pose swapped with the first
    pass's other candidate, 68° off, and counted not confident) is set right by the second
    pass from its alternatives (the right pose among them); without them, from its own pose
    turned (the turned starts' fits checked against their start, not against the wrong pose)."""
    frames, ests = two_people
    fr, es = frames[:PER_PERSON], list(ests[:PER_PERSON])
    k, e = 1, ests[1]
    assert len(e.T_alternatives) >= 1
    wrong = e.T_alternatives[0]
    assert _rot_err_deg(replace(e, T_cam_head=wrong), fr[k]) > 45.0
    alts = np.concatenate([e.T_cam_head[None], e.T_alternatives[1:]])
    es[k] = replace(e, T_cam_head=wrong, fit_rms_m=1.0, T_alternatives=alts)
    out, counts = session_poses(es, model=load_model())
    assert out[k].found and _rot_err_deg(out[k], fr[k]) < 4.0
    es[k] = replace(es[k], T_alternatives=None)
    out, counts = session_poses(es, model=load_model())
    assert out[k].found and _rot_err_deg(out[k], fr[k]) < 6.0
    # with no turned starts either, it stays wrong
    out, counts = session_poses(es, replace(SessionParams(), start_turns_deg=()),
                                model=load_model())
    assert out[k].found and _rot_err_deg(out[k], fr[k]) > 45.0


def _stereo_session(seed=6161, person=3, n=30):
    """One strongly-noised person: ``n`` frames of a widened head of the training generator
    through the stereo camera model (as the session mode was checked on, seed 6161)."""
    from headadapt_cli.headpose.scenes import PoseRanges, sample_head_pose, scene_for_head
    from headadapt_cli.headpose.widen import (
        Widening,
        random_extras,
        render_widened,
        widen_subject,
    )
    from headadapt_cli.sim.kinect import kinect_depth_camera

    w = Widening(fraction=1.0, camera_probs=(0.0, 0.0, 1.0), occlusion_prob=0.0)
    cam = kinect_depth_camera(640, 480)
    rw = np.random.default_rng([seed, person, 99])
    s = widen_subject(rw, subject_shapes(8, seed)[person], w)
    extras = random_extras(rw, s, w)
    out = []
    for j in range(n):
        rng = np.random.default_rng([seed, person, j])
        T = sample_head_pose(rng, cam, PoseRanges())
        depth, _ = render_widened(cam, scene_for_head(rng, s, T, occlusion_prob=0.0), T, rng, w,
                                  extras, [])
        out.append((depth, cam, T))
    return out


def test_depth_noise_of_points_on_a_noisy_plane_and_on_a_smooth_head():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.08, 0.08, (600, 2))
    plane = np.c_[xy, 1.0 + rng.normal(0.0, 0.002, 600)]
    assert 0.0012 < depth_noise_m(plane) < 0.0022
    ball = rng.normal(size=(600, 3))
    ball = 0.09 * ball / np.linalg.norm(ball, axis=1, keepdims=True)
    assert depth_noise_m(ball) < 0.001


def test_frames_of_a_noisier_camera_are_found_within_their_own_depth_noise(two_people):
    """Stereo depth is rougher than Kinect's: frames the first pass refused fit the person's
    surface at 2.8-3.7 mm, above a confident frame's limit but within 1.6 times their own depth
    noise; the Kinect frames of the generator's own heads keep the fixed limit."""
    model = load_model()
    session = _stereo_session()
    ests = [estimate_frame(model, d, K, keep_points=True) for d, K, _ in session]
    fixed, c0 = session_poses(ests, replace(SessionParams(), recover_noise_ratio=0.0), model)
    noisy, c1 = session_poses(ests, SessionParams(), model)
    assert c1["recovered"] >= c0["recovered"] + 3
    new = [i for i, (a, b) in enumerate(zip(fixed, noisy)) if b.found and not a.found]
    assert len(new) == c1["recovered"] - c0["recovered"]
    err = [float(np.degrees(rotation_distance(noisy[i].T_cam_head[3:], session[i][2][3:])))
           for i in new]
    assert np.median(err) < 12.0
    noise = [depth_noise_m(e.points_cam_m) for e in ests if e.points_cam_m is not None]
    assert np.median(noise) > 0.0015
    # Kinect v1 frames of the generator's own heads: 0.7-1.5 mm, under the fixed limit / 1.6
    kinect = [depth_noise_m(e.points_cam_m) for e in two_people[1] if e.points_cam_m is not None]
    params = SessionParams()
    assert params.recover_noise_ratio * max(kinect) < params.confident_rms_m
