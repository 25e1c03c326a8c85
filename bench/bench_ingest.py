"""Ingest throughput and memory on a ≥ 1 GB log with 640x480 16UC1 depth frames.

Builds, in a temporary directory, one Baxter + Kinect session (depth 30 Hz, joint states
100 Hz in the real 17-name layout with finger messages, endpoint states 2x100 Hz, gripper
states 2x20 Hz, head poses 30 Hz, /tf_static) as an uncompressed ROS 1 ``.bag`` and a zstd
``.mcap``, plus a bag a quarter of the size. Each measurement runs in a fresh process:

- ``bare``: the container library iterating every raw message (rosbags' ROS 1 reader, mcap's
  seeking reader), the floor any reader of the file pays;
- ``ingest``: ``headadapt_cli.ingest.ingest`` on the same file to a demonstration set.

Both decompress zstd with the same library (``zstandard``, the ``mcap`` library's); neither
deserialises a depth image (ingest never reads them). Prints size, wall and CPU seconds and GB/s
of both, the ratios (ingest throughput over bare; target ≥ 0.8), best of ``--runs`` each, the
load average, whether Python writes bytecode (``PYTHONDONTWRITEBYTECODE``: the modules ingest
imports while it runs are compiled from source in every run when it is set), and the peak RSS of
the ingest process (target ≤ 300 MB; the quarter-size bag shows it is flat in log length). On a
shared machine the CPU ratio is the comparable figure.
Run: ``python bench/bench_ingest.py [--gb 1.0] [--keep DIR] [--runs 3] [--only quarter]`` (a few
minutes; with ``--keep`` the logs are built once and read again by later runs; ``--only`` measures
some of the logs: ``bag``, ``mcap``, ``quarter``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's headadapt

W, H = 640, 480
FRAME_BYTES = W * H * 2
T0 = 1_700_000_000_000_000_000
ARM = [f"{a}_{j}" for a in ("left", "right") for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")]
NAMES = sorted(ARM + ["head_nod", "head_pan", "torso_t0"])
CAM = "camera_rgb_optical_frame"


def _depth_frames(n: int, rng: np.random.Generator) -> list[bytes]:
    """``n`` distinct depth images [mm]: a person-sized blob before a wall, sensor noise,
    quantisation and no-return holes, so that zstd compresses them about as real ones."""
    yy, xx = np.mgrid[0:H, 0:W]
    out = []
    for k in range(n):
        wall = 2500 + 2 * (xx - W / 2) + 300 * np.sin(yy / 90.0 + k)
        r2 = ((xx - 300 - 8 * k) ** 2 + (yy - 220) ** 2) / 110.0 ** 2
        z = np.where(r2 < 1, 1100 + 120 * r2, wall)
        z = z + rng.normal(0, 1.5 + z / 1500.0, z.shape)
        z = np.round(z / 4) * 4
        z[rng.random(z.shape) < 0.02] = 0
        z[:, :8] = 0
        out.append(z.astype("<u2").tobytes())
    return out


def build(path: Path, container: str, duration_s: float, compression: str | None) -> None:
    from headadapt_cli.logs.writer import open_writer

    rng = np.random.default_rng(0)
    frames = _depth_frames(24, rng)
    kw = {"compression": compression} if container != "ros1-bag" else {}
    events: list[tuple[int, int, str, object]] = []

    def add(t_ns: int, topic: str, msg: object, order: int = 0) -> None:
        events.append((t_ns, order, topic, msg))

    for i in range(int(duration_s * 100)):
        t = T0 + i * 10_000_000
        s = i / 100.0
        q = {n: 0.3 * np.sin(s + k) for k, n in enumerate(ARM)}
        add(t, "/robot/joint_states", {"header": {"stamp": t}, "name": NAMES,
                                       "position": [q.get(n, 0.0) for n in NAMES],
                                       "velocity": [0.0] * 17, "effort": [0.0] * 17})
        if i % 5 == 0:
            for name in ("l_gripper_l_finger_joint", "r_gripper_l_finger_joint"):
                add(t, "/robot/joint_states", {"header": {"stamp": t}, "name": [name],
                                               "position": [0.02]})
            for arm in ("left", "right"):
                add(t, f"/robot/end_effector/{arm}_gripper/state",
                    {"timestamp": t, "position": 100.0 - 40 * (1 + np.sin(s))})
        for arm, y in (("left", 0.3), ("right", -0.3)):
            add(t, f"/robot/limb/{arm}/endpoint_state", {"header": {"stamp": t}, "pose": {
                "position": {"x": 0.6 + 0.1 * np.sin(s), "y": y, "z": 0.2},
                "orientation": {"x": 0.0, "y": 1.0, "z": 0.0, "w": 0.0}}})
    for i in range(int(duration_s * 30)):
        t = T0 + i * 33_333_333
        s = i / 30.0
        add(t, "/head_pose", {"header": {"stamp": t, "frame_id": CAM}, "pose": {
            "position": {"x": 0.1 * np.sin(s), "y": 0.0, "z": 1.2},
            "orientation": {"x": 0.0, "y": 1.0, "z": 0.0, "w": 0.0}}})
        add(t, "/camera/depth_registered/image_raw", {
            "header": {"stamp": t, "frame_id": CAM}, "height": H, "width": W,
            "encoding": "16UC1", "step": 2 * W, "data": frames[i % len(frames)]})
    add(T0, "/tf_static", {"transforms": [{
        "header": {"stamp": T0, "frame_id": "base"}, "child_frame_id": CAM,
        "transform": {"translation": {"x": 0.1, "z": 0.8},
                      "rotation": {"x": -0.5, "y": 0.5, "z": -0.5, "w": 0.5}}}]}, -1)
    events.sort(key=lambda e: (e[0], e[1]))
    types = {"/robot/joint_states": "sensor_msgs/msg/JointState",
             "/head_pose": "geometry_msgs/msg/PoseStamped",
             "/camera/depth_registered/image_raw": "sensor_msgs/msg/Image",
             "/tf_static": "tf2_msgs/msg/TFMessage"}
    for arm in ("left", "right"):
        types[f"/robot/limb/{arm}/endpoint_state"] = "baxter_core_msgs/msg/EndpointState"
        types[f"/robot/end_effector/{arm}_gripper/state"] = "baxter_core_msgs/msg/EndEffectorState"
    with open_writer(path, container, **kw) as w:
        for topic, msgtype in types.items():
            w.add_topic(topic, msgtype, latched=topic == "/tf_static")
        for t, _, topic, msg in events:
            w.write(topic, t + 1_000_000, msg)


# --- measurements, each in its own process -----------------------------------------------------

def _bare(path: Path) -> int:
    """Iterate every raw message with the container library; bytes of payload."""
    total = 0
    if path.suffix == ".bag":
        from rosbags.rosbag1 import Reader

        with Reader(path) as reader:
            for _, _, data in reader.messages():
                total += len(data)
    else:
        from mcap.reader import make_reader

        with path.open("rb") as f:
            for _, _, message in make_reader(f).iter_messages(log_time_order=False):
                total += len(message.data)
    return total


def _ingest(path: Path, out: Path) -> int:
    from headadapt_cli.ingest import ingest, load_options

    result = ingest([path], out, load_options(), force=True)
    return len(result.demos[0].t_s)


def child(mode: str, path: str, out: str) -> None:
    # imports are a constant of the interpreter, not throughput: done before timing, alike for
    # both modes
    import pandas  # noqa: F401
    import pinocchio  # noqa: F401
    import pyarrow.parquet  # noqa: F401
    import scipy.linalg  # noqa: F401
    import scipy.spatial.transform  # noqa: F401

    import headadapt_cli.ingest  # noqa: F401
    import headadapt_cli.kinematics  # noqa: F401
    import headadapt_cli.logs  # noqa: F401

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t, cpu = time.perf_counter(), time.process_time()
    n = _bare(Path(path)) if mode == "bare" else _ingest(Path(path), Path(out))
    dt, dcpu = time.perf_counter() - t, time.process_time() - cpu
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"seconds": dt, "cpu_s": dcpu, "n": n, "rss_mb": rss / 1024,
                      "rss_import_mb": rss0 / 1024}))


def measure(mode: str, path: Path, out: Path) -> dict:
    proc = subprocess.run([sys.executable, __file__, "--child", mode, str(path), str(out)],
                          capture_output=True, text=True, check=True)
    return json.loads(proc.stdout)


def best(mode: str, path: Path, out: Path, runs: int) -> dict:
    """The fastest of ``runs`` by wall time and, separately, by CPU time."""
    results = [measure(mode, path, out) for _ in range(runs)]
    return {**min(results, key=lambda r: r["seconds"]),
            "cpu_s": min(r["cpu_s"] for r in results)}


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gb", type=float, default=1.0, help="Size of the depth payload [GB].")
    ap.add_argument("--keep", type=Path, help="Build the logs here and keep them.")
    ap.add_argument("--runs", type=int, default=3, help="Runs of each measurement (best kept).")
    ap.add_argument("--only", action="append", choices=("bag", "mcap", "quarter"),
                    help="Measure this log only (repeatable; default: all three).")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    tmp = args.keep or Path(tempfile.mkdtemp(prefix="bench_ingest_"))
    tmp.mkdir(parents=True, exist_ok=True)
    duration = np.ceil(args.gb * 1e9 / (FRAME_BYTES * 30))
    logs = [("uncompressed .bag", tmp / "big.bag", "ros1-bag", None, duration),
            ("zstd .mcap", tmp / "big.mcap", "mcap-ros2", "zstd", duration),
            ("uncompressed .bag, 1/4", tmp / "quarter.bag", "ros1-bag", None, duration / 4)]
    if args.only:
        logs = [lg for lg, key in zip(logs, ("bag", "mcap", "quarter")) if key in args.only]
    try:
        for label, path, container, compression, d in logs:
            if not path.exists():
                t = time.perf_counter()
                build(path, container, d, compression)
                print(f"built {label}: {path.stat().st_size / 1e9:.2f} GB, {d:.0f} s of log "
                      f"in {time.perf_counter() - t:.0f} s", flush=True)
        bytecode = "not written" if os.environ.get("PYTHONDONTWRITEBYTECODE") else "written"
        print(f"load average {_load()}; best of {args.runs}; bytecode {bytecode} "
              "(PYTHONDONTWRITEBYTECODE)", flush=True)
        print(f"{'log':<24} {'file GB':>8} {'payload':>8} {'bare s':>7} {'CPU s':>6} "
              f"{'GB/s':>6} {'ingest s':>9} {'CPU s':>6} {'GB/s':>6} {'ratio':>6} "
              f"{'CPU':>5} {'peak MB':>8} {'import MB':>9}")
        for label, path, *_ in logs:
            size = path.stat().st_size / 1e9
            bare = best("bare", path, tmp / "out.parquet", args.runs)
            ing = best("ingest", path, tmp / "out.parquet", args.runs)
            ratio = bare["seconds"] / ing["seconds"]
            payload = bare["n"] / 1e9
            print(f"{label:<24} {size:8.2f} {payload:8.2f} {bare['seconds']:7.2f} "
                  f"{bare['cpu_s']:6.2f} {payload / bare['seconds']:6.2f} "
                  f"{ing['seconds']:9.2f} {ing['cpu_s']:6.2f} {payload / ing['seconds']:6.2f} "
                  f"{ratio:6.2f} {bare['cpu_s'] / ing['cpu_s']:5.2f} {ing['rss_mb']:8.0f} "
                  f"{ing['rss_import_mb']:9.0f}", flush=True)
        print(f"load average {_load()}")
        print("GB/s of message payload by wall time; ratio = ingest throughput / bare iteration "
              "by wall time, CPU = the same by CPU time (target >= 0.8 on the >= 1 GB logs and "
              "the quarter-size bag); peak RSS of the ingest process (target <= 300 MB; "
              "'import MB' after importing the libraries, before reading)")
    finally:
        if args.keep is None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
