"""Head-pose accuracy and speed on two families of heads never used in training.

Training family: rendered by the simulator (its person model, the one the forest and the head
shape model were trained on) with subjects from a seed no model was trained on. Held-out family:
heads built another way (:mod:`headadapt_cli.headpose.heldout`: superellipsoid and implicit
surfaces, other proportions, hair volumes, beards, glasses, caps), through the same Kinect v1
depth model; nothing in training or tuning uses it. Both: yaw ±75°, pitch ±60°, roll ±30°, 640x480,
Kinect v1 noise; the training family 0.6–1.5 m, the held-out one 0.7–1.3 m.

Each family is cut into sessions, ``--session-frames`` frames of one person each, and measured
first pass (each frame alone, :func:`estimate_frame`) and in session mode (:mod:`.session`:
every frame fitted again to the person's surface fused from the confident frames). The two head
models put the head centre in different places: the held-out family's constant head-frame offset
(median over its frames of ``R_trueᵀ(c_est − c_true)``) is printed and removed before its centre
figure; its constant rotation (the mean rotation error) is printed, not removed. The head-frame
floor of each family (:func:`frame_floor`) is printed beside them: the shape model fitted to each
person's head points placed at their true poses, and the true poses' error in that fitted
frame, what even exact per-frame fits keep where the family puts its head frame elsewhere on a
person's face than the shape model does (fitted from the true frame for ``FLOOR_ITERATIONS``
steps: with the session's 10, a fit started 10° off in pitch ended several degrees from the one
started in the true frame, and the floor was lower than the shape model's own frame; with 150,
the fits from the true frame and from ±10° in pitch end within 1° of each other for 35 of the
46 training-generator persons of seeds 4242, 4343, 7171, 7272, 5150 and 6060 (17 with 10
steps; median spread 0.19°, 2.31° with 10), up to 12° apart for the others: a person's
frame can have two minima). Frame rates are
printed as ratios to the camera's 30 frames/s, measured in the same run, one core (the time of a
frame: the least of ``--repeats`` runs; on a loaded machine single runs vary a lot): the single
pass as ``estimate-head --single-pass`` runs it (no head points kept, the same poses), timed
frame by frame beside the session mode's first pass, which keeps them, and the session mode
overall (its first and second pass).

Run: ``.venv/bin/python bench/bench_headpose.py [--frames 600] [--heldout 300] [--empty 200]
[--own-empty N] [--cache DIR] [--model FILE]``; ``--cache`` keeps the rendered held-out frames
(slow to render: its surfaces are sphere traced) for the next run.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's headadapt

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # one core
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402

import numpy as np  # noqa: E402

from headadapt_cli.camera import PinholeCamera  # noqa: E402
from headadapt_cli.geometry import matrix_to_quat, pose_mul, quat_to_matrix  # noqa: E402
from headadapt_cli.headpose.estimate import estimate_frame  # noqa: E402
from headadapt_cli.headpose.frames import matrix_to_rotvec, rotvec_to_matrix  # noqa: E402
from headadapt_cli.headpose.modelio import load_model  # noqa: E402
from headadapt_cli.headpose.session import (  # noqa: E402
    SessionParams,
    session_poses,
    shape_model_frame,
)
from headadapt_cli.headpose.trainset import FrameSpec, render_frames  # noqa: E402
from headadapt_cli.headpose.validate import pose_errors  # noqa: E402

BENCH_SEED = 90210          # training uses seed 1, validation seed 1001
HELDOUT_SEED = 31337
CAMERA_FPS = 30.0
TARGETS = {"mae": 3.0, "median_geodesic": 2.5, "median_centre_mm": 8.0, "detection": 0.98,
           "single_ratio": 2.0, "session_ratio": 1.0}


@dataclass(frozen=True)
class Frame:
    """What the bench needs of a frame of either family."""

    depth_m: np.ndarray
    intrinsics: PinholeCamera
    T_cam_head: np.ndarray | None
    person: int


def training_family(n: int, empty: int, per_session: int) -> list[Frame]:
    subjects = max(1, n // per_session)
    spec = FrameSpec(n + empty, BENCH_SEED, n_subjects=subjects,
                     empty_fraction=empty / max(n + empty, 1))
    return [Frame(f.depth_m, f.intrinsics, f.T_cam_head,
                  f.index % subjects if f.T_cam_head is not None else -1)
            for f in render_frames(spec)]


def heldout_family(n: int, empty: int, per_session: int, cache: str | None) -> list[Frame]:
    from headadapt_cli.headpose.heldout import heldout_frames
    from headadapt_cli.sim.kinect import kinect_depth_camera

    heads = max(1, n // per_session)
    path = Path(cache) / f"heldout_{HELDOUT_SEED}_{n}_{heads}_{empty}.npz" if cache else None
    if path is not None and path.exists():
        z = np.load(path)
        cam = kinect_depth_camera(640, 480)
        out = []
        for d, T, h in zip(z["depth_mm"], z["T"], z["head"]):
            depth = d.astype(np.float32) * np.float32(0.001)
            depth[d == 0] = np.nan
            out.append(Frame(depth, cam, None if np.isnan(T).any() else T, int(h)))
        print(f"  (held-out frames read from {path})")
        return out
    out = [Frame(f.depth_m, f.intrinsics, f.T_cam_head, f.head)
           for f in heldout_frames(n, HELDOUT_SEED, heads, empty=empty)]
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path, depth_mm=np.array([np.nan_to_num(f.depth_m * 1000.0).astype(np.uint16)
                                     for f in out]),
            T=np.array([f.T_cam_head if f.T_cam_head is not None else np.full(7, np.nan)
                        for f in out]), head=np.array([f.person for f in out]))
    return out


def first_pass(model, frames: list[Frame], repeats: int):
    """Estimates (with the points the session mode needs), each frame's least time [s] and its
    CPU time in that run [s]; and the single pass's (``estimate-head --single-pass``: no points
    kept, so neither the frames with too few votes nor those refused for a loose fit are fitted
    further) least time [s] of each frame, timed beside it, and how many frames it gave
    another pose (none: a frame's pose does not depend on what is kept)."""
    out, times, cpu, single = [], [], [], []
    differ = 0
    for fr in frames:
        best, best_cpu, best_single = float("inf"), float("inf"), float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            alone = estimate_frame(model, fr.depth_m, fr.intrinsics)
            best_single = min(best_single, time.perf_counter() - t0)
            t0, c0 = time.perf_counter(), time.process_time()
            est = estimate_frame(model, fr.depth_m, fr.intrinsics, keep_points=True)
            wall = time.perf_counter() - t0
            if wall < best:
                best, best_cpu = wall, time.process_time() - c0
        differ += alone.found != est.found or (est.found and not np.array_equal(
            alone.T_cam_head, est.T_cam_head))
        out.append(est)
        times.append(best)
        cpu.append(best_cpu)
        single.append(best_single)
    return out, np.array(times), np.array(cpu), np.array(single), differ


def session_pass(frames: list[Frame], ests, repeats: int, model=None):
    """Session-mode estimates (one session per person, in frame order), the time [s] of the
    second pass over all of them (the least of ``repeats``) and the segments found."""
    groups: dict[int, list[int]] = {}
    for i, f in enumerate(frames):
        if f.person >= 0:
            groups.setdefault(f.person, []).append(i)
    out = list(ests)
    best, segments = float("inf"), 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        segments = 0
        for idx in groups.values():
            res, counts = session_poses([ests[i] for i in idx], model=model)
            segments += counts["segments"]
            for i, r in zip(idx, res):
                out[i] = r
        best = min(best, time.perf_counter() - t0)
    return out, best, segments


def figures(frames: list[Frame], ests, offset_head_m=None, forest_only=False) -> dict:
    person = [(f, e) for f, e in zip(frames, ests) if f.T_cam_head is not None]
    found = [(f, e) for f, e in person if e.found]
    out: dict = {"n": len(person), "detection": len(found) / max(len(person), 1),
                 "false": sum(e.found for f, e in zip(frames, ests) if f.T_cam_head is None),
                 "n_empty": sum(f.T_cam_head is None for f in frames)}
    if not found:
        return out
    T_est = np.array([e.T_cam_head_forest if forest_only else e.T_cam_head for _, e in found])
    T_true = np.array([f.T_cam_head for f, _ in found])
    R_true = quat_to_matrix(T_true[:, 3:])
    local = np.einsum("nji,nj->ni", R_true, T_est[:, :3] - T_true[:, :3])
    if offset_head_m is not None:
        T_true = T_true.copy()
        T_true[:, :3] += np.einsum("nij,j->ni", R_true, offset_head_m)
    err = pose_errors(T_est, T_true)
    rv = matrix_to_rotvec(np.einsum("nji,njk->nik", R_true, quat_to_matrix(T_est[:, 3:])))
    bias = rv.mean(0)
    out.update(mae=err.ypr_deg.mean(0), med=float(np.median(err.geodesic_deg)),
               mean=float(err.geodesic_deg.mean()),
               p90=float(np.percentile(err.geodesic_deg, 90)),
               centre=float(np.median(err.centre_mm)),
               centre_own=float(np.median(np.linalg.norm(
                   local - np.median(local, axis=0), axis=1))) * 1000.0,
               measured_mm=1000.0 * np.median(local, axis=0),
               offset_mm=None if offset_head_m is None else 1000.0 * np.asarray(offset_head_m),
               bias_deg=np.degrees(bias), within5=float(np.mean(err.geodesic_deg < 5)),
               within10=float(np.mean(err.geodesic_deg < 10)),
               med_own=_median_own_frame([f.person for f, _ in found], T_est, T_true, rv,
                                         err.geodesic_deg))
    return out


def _median_own_frame(person: list[int], T_est, T_true, rv, geodesic_deg) -> float:
    """The geodesic median [deg] once each person's constant rotation is removed: the median
    rotation error (head frame) of their frames within 20° of the truth, taken off all their
    frames. Not a target (the targets remove only the family's constant shift): what a
    head frame of the person's own would leave, beside the head-frame floor."""
    person_a = np.asarray(person)
    T_fixed = np.array(T_est, float)
    for k in np.unique(person_a):
        m = person_a == k
        near = m & (geodesic_deg < 20.0)
        if near.sum() < 3:
            continue
        R_off = rotvec_to_matrix(np.median(rv[near], axis=0))
        R = quat_to_matrix(T_fixed[m, 3:]) @ R_off.T
        T_fixed[m, 3:] = matrix_to_quat(R)
    return float(np.median(pose_errors(T_fixed, T_true).geodesic_deg))


#: steps of the floor's fit (module docstring): the session's ``shape_anchor_iterations`` (10)
#: leave the fit where it starts, within a few degrees
FLOOR_ITERATIONS = 150


def frame_floor(model, frames: list[Frame], ests) -> dict:
    """The head-frame floor of a family: each person's first-pass head points placed at their
    true poses, the shape model fitted to that surface (:func:`shape_model_frame`), and the
    errors of the true poses moved into the fitted model's head frame. What a session-mode
    estimate keeps even if every frame were fitted exactly: the two constructions put the head
    frame at other places of each person's face (a per-person rotation; the family's constant
    shift is removed from the centre figure as above)."""
    groups: dict[int, list[int]] = {}
    for i, (f, e) in enumerate(zip(frames, ests)):
        if f.person >= 0 and f.T_cam_head is not None and e.points_cam_m is not None:
            groups.setdefault(f.person, []).append(i)
    T_floor, T_true, skipped = [], [], 0
    for idx in groups.values():
        truth = np.array([frames[i].T_cam_head for i in idx], float)
        G = shape_model_frame([replace(ests[i], T_cam_head=T) for i, T in zip(idx, truth)],
                              model, replace(SessionParams(),
                                             shape_anchor_iterations=FLOOR_ITERATIONS))
        if G is None:
            skipped += 1
            continue
        T_floor.append(pose_mul(truth, G))
        T_true.append(truth)
    if not T_floor:
        return {"people": 0, "skipped": skipped}
    err = pose_errors(np.concatenate(T_floor), np.concatenate(T_true))
    return {"people": len(T_floor), "skipped": skipped, "mae": err.ypr_deg.mean(0),
            "med": float(np.median(err.geodesic_deg))}


def _cell(fig: dict, key: str) -> str:
    v = fig.get(key)
    if v is None:
        return "-"
    if key == "mae":
        return f"{v[0]:.2f}/{v[1]:.2f}/{v[2]:.2f}"
    if key in ("offset_mm", "measured_mm", "bias_deg"):
        return f"{v[0]:+.1f},{v[1]:+.1f},{v[2]:+.1f}"
    if key in ("detection", "within5", "within10"):
        return f"{100 * v:.1f} %"
    if key == "false":
        return f"{v} of {fig['n_empty']}"
    return f"{v:.2f}"


def table(columns: list[tuple[str, dict]], target_col: dict | None = None) -> None:
    rows = [("MAE yaw/pitch/roll [deg]", "mae", f"≤ {TARGETS['mae']:g}"),
            ("geodesic median [deg]", "med", f"≤ {TARGETS['median_geodesic']:g}"),
            ("  each person's rotation removed", "med_own", ""),
            ("geodesic mean [deg]", "mean", ""), ("geodesic p90 [deg]", "p90", ""),
            ("within 5 / 10 deg", "within5", ""), ("", "within10", ""),
            ("head centre median [mm]", "centre", f"≤ {TARGETS['median_centre_mm']:g}"),
            ("  its own offset removed [mm]", "centre_own", ""),
            ("  head-frame offset measured [mm]", "measured_mm", ""),
            ("  head-frame offset removed [mm]", "offset_mm", ""),
            ("  mean rotation error [deg]", "bias_deg", ""),
            ("detection", "detection", f"≥ {100 * TARGETS['detection']:g} %"),
            ("poses without a person", "false", "0")]
    w = 21
    print(f"  {'':34s}" + "".join(f"{c[:w]:>{w}s}" for c, _ in columns) + "   target")
    for label, key, target in rows:
        print(f"  {label:34s}" + "".join(f"{_cell(f, key):>{w}s}" for _, f in columns)
              + (f"   {target}" if target else ""))
    if target_col is not None:
        f = target_col
        checks = {"MAE": "mae" in f and max(f["mae"]) <= TARGETS["mae"],
                  "median": f.get("med", 99) <= TARGETS["median_geodesic"],
                  "centre": f.get("centre", 99) <= TARGETS["median_centre_mm"],
                  "detection": f["detection"] >= TARGETS["detection"],
                  "no false poses": f["false"] == 0}
        print("  targets on the held-out family, session mode: "
              + ", ".join(f"{k} {'ok' if v else 'MISSED'}" for k, v in checks.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600, help="training-family frames")
    ap.add_argument("--heldout", type=int, default=300, help="held-out-family frames")
    ap.add_argument("--empty", type=int, default=200, help="frames without a person, each family")
    ap.add_argument("--own-empty", type=int, default=None,
                    help="frames without a person of the training family (default: --empty)")
    ap.add_argument("--session-frames", type=int, default=30)
    ap.add_argument("--occluded", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--model", default=None)
    a = ap.parse_args()
    model = load_model(a.model)
    t = model.training
    print(f"model: {a.model or 'shipped'}; {model.forest.n_trees} trees, {model.forest.n_nodes} "
          f"nodes; trained by: {t.get('command', '?')}")
    t0 = time.perf_counter()
    own_empty = a.empty if a.own_empty is None else a.own_empty
    fam = {"training": training_family(a.frames, own_empty, a.session_frames),
           "held-out": heldout_family(a.heldout, a.empty, a.session_frames, a.cache)}
    print(f"rendered in {time.perf_counter() - t0:.1f} s (not timed below); sessions of "
          f"{a.session_frames} frames of one person")
    for fr in fam["training"][:3]:
        estimate_frame(model, fr.depth_m, fr.intrinsics)
    cols: list[tuple[str, dict]] = []
    speed, floors = [], []
    final = None
    for name, frames in fam.items():
        ests, times, cpu, t_single, differ = first_pass(model, frames, a.repeats)
        sess, t_second, segments = session_pass(frames, ests, a.repeats, model)
        off_m = None
        if name == "held-out":
            measured = figures(frames, ests).get("measured_mm")
            off_m = None if measured is None else measured / 1000.0
        fl = frame_floor(model, frames, ests)
        floors.append(f"  {name}: MAE yaw/pitch/roll " + (
            f"{fl['mae'][0]:.2f}/{fl['mae'][1]:.2f}/{fl['mae'][2]:.2f} deg, geodesic median "
            f"{fl['med']:.2f} deg" if fl["people"] else "-")
            + f" ({fl['people']} {'person' if fl['people'] == 1 else 'people'}; "
              f"{fl['skipped']} whose fit was refused)")
        first_fig = figures(frames, ests, off_m)
        sess_fig = figures(frames, sess, off_m)
        cols += [(f"{name} forest", figures(frames, ests, off_m, forest_only=True)),
                 (f"{name} 1st pass", first_fig), (f"{name} session", sess_fig)]
        n = len(frames)
        single = n / t_single.sum() / CAMERA_FPS
        overall = n / (times.sum() + t_second) / CAMERA_FPS
        speed.append(f"  {name}: single pass {1000 * t_single.mean():.1f} ms/frame = "
                     f"{single:.2f} x 30 fps (target ≥ {TARGETS['single_ratio']:g}; "
                     f"{differ} frames with another pose than the first pass); session mode: "
                     f"first pass {1000 * times.mean():.1f} ms/frame "
                     f"({1000 * cpu.mean():.1f} ms CPU), second pass "
                     f"{1000 * t_second / n:.1f} ms/frame, overall {overall:.2f} x "
                     f"30 fps (target ≥ {TARGETS['session_ratio']:g}); {segments} segments "
                     f"found in {len({f.person for f in frames if f.person >= 0})} sessions")
        final = sess_fig
    print("\nthe two families, first pass and session mode (offset: the held-out family's "
          "constant head-frame offset, measured on its first pass and removed from both)")
    table(cols, final)
    print("\nhead-frame floor (the shape model fitted to each person's head points placed at the "
          "true poses; the true poses in the fitted model's head frame: an error that no "
          "estimator whose head frame is the shape model's removes):")
    print("\n".join(floors))
    print(f"\nframe rates, one core, same run (load average {os.getloadavg()[0]:.1f} at the "
          "end: under load they say little, CPU time per frame says more):")
    print("\n".join(speed))
    if a.occluded:
        occ = [Frame(f.depth_m, f.intrinsics, f.T_cam_head, 0) for f in render_frames(
            FrameSpec(a.occluded, BENCH_SEED + 1, n_subjects=a.occluded, occlusion_prob=1.0))]
        ests = first_pass(model, occ, 1)[0]
        print("\na hand or an object in front of the face (training family, first pass):")
        table([("occluded", figures(occ, ests))])


if __name__ == "__main__":
    main()
