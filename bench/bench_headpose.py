"""Head-pose accuracy and speed on rendered frames of subject shapes never used in training.

Frames: yaw ±75°, pitch ±60°, roll ±30° (uniform, relative to a head facing the camera),
head centre 0.6–1.5 m away and anywhere in the central 70 % of the 640x480 image, Kinect v1
noise; subjects from a seed no model was trained on. Prints, for the shipped model (or
``--model``), the figures of the targets (MAE per angle ≤ 3°, median geodesic ≤ 2.5°, head centre
≤ 8 mm median, detection ≥ 98 %, no pose without a person, ≥ 60 frames/s on one core) for the
full estimator and, as the baseline in the same process, for the forest votes alone; then the
same on frames with a hand or an object in front of the face. The time of a frame is the least
of three runs of it (single runs on a shared machine vary by ±15 %; their mean is printed too).

Run: ``.venv/bin/python bench/bench_headpose.py [--frames 1000] [--empty 200] [--model FILE]``
(about 4 minutes; the figures of a few hundred frames swing by a degree with a handful of
profile views).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # one core
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from headadapt_cli.headpose.estimate import estimate_frame  # noqa: E402
from headadapt_cli.headpose.modelio import load_model  # noqa: E402
from headadapt_cli.headpose.trainset import FrameSpec, render_frames  # noqa: E402
from headadapt_cli.headpose.validate import pose_errors  # noqa: E402

BENCH_SEED = 90210          # training uses seed 1, validation seed 1001
REPEATS = 3                 # timed runs per frame (the least counts)
TARGETS = {"mae": 3.0, "median_geodesic": 2.5, "median_centre_mm": 8.0, "detection": 0.98,
           "fps": 60.0}


def run(model, frames, repeats=1):
    """Estimates of every frame, and its time [s]: the least of ``repeats`` runs (the frames
    are independent; the least is the estimator's own time, without the interference of a
    shared machine), with the time of the first run."""
    out, times, first = [], [], []
    for fr in frames:
        best = float("inf")
        for k in range(repeats):
            t0 = time.perf_counter()
            est = estimate_frame(model, fr.depth_m, fr.intrinsics)
            dt = time.perf_counter() - t0
            best = min(best, dt)
            if k == 0:
                first.append(dt)
        times.append(best)
        out.append(est)
    return out, (np.array(times), np.array(first))


def summary(label, frames, ests, times, forest_only=False):
    person = [(f, e) for f, e in zip(frames, ests) if f.T_cam_head is not None]
    empty = [(f, e) for f, e in zip(frames, ests) if f.T_cam_head is None]
    found = [(f, e) for f, e in person if e.found]
    det = len(found) / max(len(person), 1)
    false = sum(e.found for _, e in empty)
    print(f"\n{label}: {len(person)} frames with a person, {len(empty)} without")
    if found:
        T_est = np.array([e.T_cam_head_forest if forest_only else e.T_cam_head for _, e in found])
        err = pose_errors(T_est, np.array([f.T_cam_head for f, _ in found]))
        mae = err.ypr_deg.mean(0)
        ok = lambda good: "ok" if good else "MISSED"  # noqa: E731
        print(f"  MAE yaw / pitch / roll     {mae[0]:6.2f} / {mae[1]:5.2f} / {mae[2]:5.2f} deg   "
              f"target ≤ {TARGETS['mae']:g}  {ok(mae.max() <= TARGETS['mae'])}")
        med = np.median(err.geodesic_deg)
        print(f"  geodesic median / mean / p90 {med:5.2f} / {err.geodesic_deg.mean():5.2f} / "
              f"{np.percentile(err.geodesic_deg, 90):5.2f} deg  target median ≤ "
              f"{TARGETS['median_geodesic']:g}  {ok(med <= TARGETS['median_geodesic'])}")
        cm = np.median(err.centre_mm)
        print(f"  head centre median / mean  {cm:6.2f} / {err.centre_mm.mean():5.2f} mm      "
              f"target ≤ {TARGETS['median_centre_mm']:g}  "
              f"{ok(cm <= TARGETS['median_centre_mm'])}")
        print(f"  frames within 5 deg / 10 deg {100 * np.mean(err.geodesic_deg < 5):5.1f} / "
              f"{100 * np.mean(err.geodesic_deg < 10):5.1f} %")
    print(f"  detection                  {100 * det:6.2f} %            target ≥ "
          f"{100 * TARGETS['detection']:g}  {'ok' if det >= TARGETS['detection'] else 'MISSED'}")
    if empty:
        print(f"  poses on frames without a person  {false} of {len(empty)}        target 0  "
              f"{'ok' if false == 0 else 'MISSED'}")
    if times is not None:
        least, first = times
        fps = 1.0 / least.mean()
        print(f"  time per 640x480 frame     {1000 * least.mean():6.2f} ms mean, "
              f"{1000 * np.percentile(least, 95):.2f} ms p95 -> {fps:.1f} frames/s   "
              f"target ≥ {TARGETS['fps']:g}  {'ok' if fps >= TARGETS['fps'] else 'MISSED'}")
        print(f"    (least of {REPEATS} runs per frame; one run each: {1000 * first.mean():.2f} ms "
              f"mean -> {1.0 / first.mean():.1f} frames/s)")
    for what, items in (("missed head", person), ("no person", empty)):
        reasons: dict[str, int] = {}
        for _, e in items:
            if not e.found:
                key = e.reason.split(" (")[0]
                reasons[key] = reasons.get(key, 0) + 1
        for r, n in sorted(reasons.items(), key=lambda kv: -kv[1]):
            print(f"  {what}, no pose ({n}): {r}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--empty", type=int, default=200)
    ap.add_argument("--occluded", type=int, default=100)
    ap.add_argument("--model", default=None)
    a = ap.parse_args()
    model = load_model(a.model)
    t = model.training
    print(f"model: {a.model or 'shipped'}; {model.forest.n_trees} trees, {model.forest.n_nodes} "
          f"nodes; trained by: {t.get('command', '?')}")
    t0 = time.perf_counter()
    n = a.frames + a.empty
    frames = list(render_frames(FrameSpec(n, BENCH_SEED, n_subjects=n,
                                          empty_fraction=a.empty / max(n, 1))))
    print(f"rendered {len(frames)} frames in {time.perf_counter() - t0:.1f} s (not timed below)")
    t0 = time.perf_counter()
    for fr in frames[:3]:
        estimate_frame(model, fr.depth_m, fr.intrinsics)
    print(f"compiled loops loaded (or compiled, the first time) in {time.perf_counter() - t0:.1f} s"
          f" (not timed below)")
    ests, times = run(model, frames, REPEATS)
    summary("full estimator (forest votes + head shape model fit)", frames, ests, times)
    summary("baseline: forest votes alone, same run (same detections)", frames, ests, None,
            forest_only=True)
    bare = model.with_settings(refine=False)
    ests_b, times_b = run(bare, frames, REPEATS)
    summary("forest alone, no refinement step (detection and speed without it)", frames, ests_b,
            times_b, forest_only=True)
    print(f"\nspeed ratio full / forest alone: {times[0].mean() / times_b[0].mean():.2f}")
    if a.occluded:
        occ = list(render_frames(FrameSpec(a.occluded, BENCH_SEED + 1, n_subjects=a.occluded,
                                           occlusion_prob=1.0)))
        ests_o, times_o = run(model, occ, REPEATS)
        summary("a hand or an object in front of the face", occ, ests_o, times_o)


if __name__ == "__main__":
    main()
