"""Frames per second of the Kinect v1 renderer at 640x480 on one core (one thread).

Prints fps for depth with the full noise model, exact depth (noise off) and the shaded RGB image,
over varied subjects, head poses (yaw ±75°, pitch ±60°, roll ±30°), distances 0.6–1.5 m and an
occluder in every third frame; and, as a baseline run in the same process, exact depth cast without
the projected bounding boxes (every primitive over the whole image).

    python bench/bench_render.py [--frames N] [--width W --height H]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's headadapt

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from headadapt_cli.sim import (  # noqa: E402
    Scene,
    kinect_depth_camera,
    kinect_rgb_camera,
    random_occluder,
    render_depth,
    render_rgb,
    subject_shapes,
)
from headadapt_cli.sim.person import scene_primitives  # noqa: E402
from headadapt_cli.sim.render import cast_primitives  # noqa: E402


def make_frames(n: int, seed: int = 0) -> list[tuple[Scene, np.ndarray]]:
    rng = np.random.default_rng(seed)
    subjects = subject_shapes(8, seed)
    frames = []
    for i in range(n):
        s = subjects[i % len(subjects)]
        head = (rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(0.6, 1.5))
        scene = Scene.facing(s, head, body_yaw_rad=rng.uniform(-0.3, 0.3))
        T = scene.head_pose(np.deg2rad(rng.uniform(-75, 75)), np.deg2rad(rng.uniform(-60, 60)),
                            np.deg2rad(rng.uniform(-30, 30)))
        if i % 3 == 0:
            scene = scene.with_occluders((random_occluder(rng, s, T),))
        frames.append((scene, T))
    return frames


def fps(fn, frames) -> tuple[float, float]:
    """Frames per second of wall-clock time and of this process's CPU time."""
    fn(*frames[0])                                   # warm the caches
    t0, c0 = time.perf_counter(), time.process_time()
    for scene, T in frames:
        fn(scene, T)
    return (len(frames) / (time.perf_counter() - t0), len(frames) / (time.process_time() - c0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    args = ap.parse_args()
    cam = kinect_depth_camera(args.width, args.height)
    rgb_cam = kinect_rgb_camera(args.width, args.height)
    frames = make_frames(args.frames)
    rng = np.random.default_rng(1)

    noisy = fps(lambda s, T: render_depth(cam, s, T, rng=rng), frames)
    exact = fps(lambda s, T: render_depth(cam, s, T, noise=False), frames)
    rgb = fps(lambda s, T: render_rgb(rgb_cam, s, T), frames)
    few = frames[: max(10, len(frames) // 10)]
    culled = fps(lambda s, T: cast_primitives(cam, scene_primitives(s, T), need_cos=False), few)
    full = fps(lambda s, T: cast_primitives(cam, scene_primitives(s, T), need_cos=False,
                                            cull=False), few)
    print(f"renderer, {args.width}x{args.height}, one thread, {len(frames)} frames "
          "(frames/s by wall clock | by CPU time of this process)")
    print(f"  depth with Kinect noise : {noisy[0]:7.1f} | {noisy[1]:7.1f}   (target >= 30)")
    print(f"  depth, noise off        : {exact[0]:7.1f} | {exact[1]:7.1f}")
    print(f"  RGB bgr8                : {rgb[0]:7.1f} | {rgb[1]:7.1f}")
    print(f"  ray casting with boxes  : {culled[0]:7.1f} | {culled[1]:7.1f}")
    print(f"  baseline without boxes  : {full[0]:7.1f} | {full[1]:7.1f}   "
          f"(boxes are {culled[1] / full[1]:.1f}x faster)")

if __name__ == "__main__":
    main()
