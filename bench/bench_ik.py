"""Inverse-kinematics figures for a robot's arm, and TRAC-IK on the same targets if installed.

    python bench/bench_ik.py [--robot baxter|jaco|panda|ur5|xarm7|so101|all] [--n-cold 2000]
                             [--paths 5] [--waypoints 2000] [--seed 0]

``--robot`` (default baxter: its left arm) runs one preset, ``all`` each in turn.
Cold start: targets are the tool poses of uniform random joint configurations within the limits
(so all reachable); success means 1 mm and 0.01 rad, checked by forward kinematics.
Tracking: smooth joint curves as the demonstrated posture; the path to track is the tool pose of
that curve moved away by up to 0.2 rad per joint (as when the head has moved), so the posture is
informative but not the answer. Reported: waypoints solved, the largest joint change between
consecutive solutions, and the time per waypoint (median of single tracker steps; mean of
``solve_path``). The same paths are also tracked without a posture, for comparison.
TRAC-IK (``pytracik``, if importable) gets the same targets: cold from the middle of the joint
ranges, tracking seeded with its previous solution. Its time-out (5 ms) is wall-clock, so its
cold success rate drops when the machine is busy.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's headadapt

import argparse
import time

import numpy as np

from headadapt_cli import geometry as g
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.robot import DEFAULT_ROBOT, PRESETS, preset_robot

POS_TOL_M = 1e-3
ROT_TOL_RAD = 1e-2
MAX_JUMP_RAD = 0.2


def smooth_paths(kin: ArmKinematics, rng: np.random.Generator, n_paths: int, n: int):
    """Yield (Q_demo, Q_ref) pairs (n, J): a smooth demonstrated curve and the path to track."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    half = 0.5 * (kin.upper_rad - kin.lower_rad)
    for _ in range(n_paths):
        ph = rng.uniform(0.0, 2 * np.pi, (3, kin.n_joints))
        wave = 0.6 * np.sin(2 * np.pi * s + ph[0]) + 0.4 * np.sin(4 * np.pi * s + ph[1])
        Q_demo = kin.neutral_rad() + 0.6 * half * wave
        Q_ref = Q_demo + 0.2 * np.sin(np.pi * s) * np.sin(6 * np.pi * s + ph[2])
        yield Q_demo, Q_ref


def within(kin: ArmKinematics, Q: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Which solutions (N, J) reach their targets (N, 7) within tolerance, by FK."""
    dp, dr = g.pose_distance(kin.fk_batch(Q), T)
    return (dp <= POS_TOL_M) & (dr <= ROT_TOL_RAD)


def max_jump(q_start: np.ndarray, Q: np.ndarray) -> float:
    return float(np.abs(np.diff(np.vstack([q_start, Q]), axis=0)).max())


def jumps_text(jumps: np.ndarray) -> str:
    return f"paths with a jump > {MAX_JUMP_RAD} rad: {(jumps > MAX_JUMP_RAD).sum()}/{len(jumps)}"


def ms(x) -> str:
    return f"{1e3 * float(x):.3f} ms"


def bench_cold(kin, targets, rng):
    times = np.empty(len(targets))
    Q = np.empty((len(targets), kin.n_joints))
    for i, T in enumerate(targets):
        t0 = time.perf_counter()
        r = kin.solve_cold(T, rng=rng)
        times[i] = time.perf_counter() - t0
        Q[i] = r.q_rad
    return within(kin, Q, targets), times


def bench_track(kin, paths, use_posture: bool):
    ok, jumps, step_times, path_times, n_total = [], [], [], 0.0, 0
    for Q_demo, Q_ref in paths:
        T = kin.fk_batch(Q_ref)
        posture = Q_demo if use_posture else None
        t0 = time.perf_counter()
        Q, _, _, _ = kin.solve_path(T, Q_ref[0], posture)
        path_times += time.perf_counter() - t0
        n_total += len(T)
        ok.append(within(kin, Q, T))
        jumps.append(max_jump(Q_ref[0], Q))
        tracker = kin.tracker(Q_ref[0])
        for i, target in enumerate(T):
            t0 = time.perf_counter()
            tracker.step(target, None if posture is None else posture[i])
            step_times.append(time.perf_counter() - t0)
    return np.concatenate(ok), np.asarray(jumps), np.asarray(step_times), path_times / n_total


def make_tracik(kin):
    try:
        import pytracik
    except ImportError:
        return None
    try:
        solver = pytracik.TRAC_IK(kin.base_frame, kin.tool_frame, kin.urdf_path.read_text(),
                                  0.005, 1e-5, pytracik.SolveType.Speed)
        joints = pytracik.get_num_joints(solver)
    except Exception as err:  # pytracik raises several types for a chain it cannot load
        print(f"tracik: cannot load the chain {kin.base_frame} → {kin.tool_frame} ({err})")
        return None
    if joints != kin.n_joints:
        print(f"tracik: its chain has {joints} joints, not the arm's {kin.n_joints}")
        return None

    def solve(T, seed):
        r = pytracik.ik(solver, seed, *T[:3], *T[3:])
        return (r[1:], True) if r[0] >= 0 else (np.asarray(seed, dtype=float), False)

    return solve


def bench_tracik_cold(kin, solve, targets):
    times = np.empty(len(targets))
    Q = np.empty((len(targets), kin.n_joints))
    seed = kin.neutral_rad()
    for i, T in enumerate(targets):
        t0 = time.perf_counter()
        Q[i], _ = solve(T, seed)
        times[i] = time.perf_counter() - t0
    return within(kin, Q, targets), times


def bench_tracik_track(kin, solve, paths):
    ok, jumps, times = [], [], []
    for _, Q_ref in paths:
        T = kin.fk_batch(Q_ref)
        Q = np.empty_like(Q_ref)
        q = Q_ref[0]
        for i, target in enumerate(T):
            t0 = time.perf_counter()
            q, _ = solve(target, q)
            times.append(time.perf_counter() - t0)
            Q[i] = q
        ok.append(within(kin, Q, T))
        jumps.append(max_jump(Q_ref[0], Q))
    return np.concatenate(ok), np.asarray(jumps), np.asarray(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", choices=(*PRESETS, "all"), default=DEFAULT_ROBOT)
    ap.add_argument("--n-cold", type=int, default=2000)
    ap.add_argument("--paths", type=int, default=5)
    ap.add_argument("--waypoints", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for name in PRESETS if args.robot == "all" else (args.robot,):
        bench_robot(name, args)


def bench_robot(name: str, args: argparse.Namespace) -> None:
    kin = ArmKinematics(preset_robot(name))
    print(f"robot {name}, arm {kin.arm}: {kin.n_joints} joints "
          f"({int(kin.continuous.sum())} continuous), {kin.base_frame} → {kin.tool_frame}"
          + ("; orientation fitted in least squares" if kin.underactuated else ""))
    rng = np.random.default_rng(args.seed)
    targets = kin.fk_batch(kin.random_q(rng, args.n_cold))
    paths = list(smooth_paths(kin, rng, args.paths, args.waypoints))
    n_wp = args.paths * args.waypoints

    ok, t = bench_cold(kin, targets, np.random.default_rng(args.seed + 1))
    print(f"ik cold: success {100 * ok.mean():.2f} % (n={len(ok)}), median {ms(np.median(t))}, "
          f"p99 {ms(np.percentile(t, 99))}")
    cold_median = np.median(t)

    ok, jumps, t, mean_path = bench_track(kin, paths, use_posture=True)
    print(f"ik track (demonstrated posture): success {100 * ok.mean():.2f} % "
          f"({args.paths} paths x {args.waypoints}), max jump {jumps.max():.3f} rad, "
          f"{jumps_text(jumps)}, median {ms(np.median(t))} per waypoint "
          f"(solve_path mean {ms(mean_path)})")
    track_median = np.median(t)

    ok, jumps, t, mean_path = bench_track(kin, paths, use_posture=False)
    print(f"ik track (no posture): success {100 * ok.mean():.2f} % (n={n_wp}), "
          f"max jump {jumps.max():.3f} rad, {jumps_text(jumps)}, "
          f"median {ms(np.median(t))} per waypoint")

    solve = make_tracik(kin)
    if solve is None:
        print("tracik: no baseline (pytracik not importable, or the chain did not load)")
        return
    ok, t = bench_tracik_cold(kin, solve, targets)
    print(f"tracik cold: success {100 * ok.mean():.2f} % (n={len(ok)}), median "
          f"{ms(np.median(t))}, p99 {ms(np.percentile(t, 99))}")
    print(f"ratio cold median time headadapt/tracik: {cold_median / np.median(t):.2f}")
    ok, jumps, t = bench_tracik_track(kin, solve, paths)
    print(f"tracik track: success {100 * ok.mean():.2f} % (n={n_wp}), max jump "
          f"{jumps.max():.3f} rad, {jumps_text(jumps)}, median {ms(np.median(t))} per waypoint")
    print(f"ratio track median time headadapt/tracik: {track_median / np.median(t):.2f}")


if __name__ == "__main__":
    main()
