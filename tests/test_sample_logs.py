"""The committed sample_logs/ are what `make sample-logs` writes, message for message.

Messages are decoded and compared rather than files or bytes: a newer container library may
write other framing, and another numpy/scipy/pinocchio build may round the last bit of a
computed joint angle otherwise. Stamps, counts, names and layouts must be equal; numbers agree
within 1e-9 of their scale (``logcompare``); rendered images by count, stamps and layout.
"""

from pathlib import Path

import numpy as np
import pytest
from logcompare import compare_logs

from headadapt_cli.sim.samples import SAMPLES
from headadapt_cli.sim.simulate import simulate

SAMPLE_DIR = Path(__file__).resolve().parents[1] / "sample_logs"


@pytest.mark.parametrize("task", sorted(SAMPLES))
def test_committed_samples_regenerate(task, tmp_path):
    manifest = simulate(tmp_path / task, SAMPLES[task])
    for f in manifest["files"]:
        committed = SAMPLE_DIR / task / f["path"]
        assert committed.exists(), f"{committed} missing: run make sample-logs"
        why = compare_logs(tmp_path / task / f["path"], committed)
        assert why == "", f"{f['path']}: {why}"


def _joint_log(path: Path, positions: np.ndarray) -> Path:
    """A real MCAP of JointState messages with the given positions (one message a row)."""
    from headadapt_cli.logs.writer import open_writer

    with open_writer(path, "mcap-ros2") as w:
        w.add_topic("/robot/joint_states", "sensor_msgs/msg/JointState")
        for i, row in enumerate(positions):
            t_ns = 1_000_000_000 + i * 10_000_000
            w.write("/robot/joint_states", t_ns, {
                "header": {"stamp": t_ns}, "name": [f"j{k}" for k in range(len(row))],
                "position": np.asarray(row, float)})
    return path


def test_comparison_forgives_last_bits_and_catches_real_changes(tmp_path):
    rng = np.random.default_rng(0)
    q = rng.uniform(-3, 3, size=(20, 7))
    ref = _joint_log(tmp_path / "ref.mcap", q)
    last_bits = np.nextafter(q, np.where(rng.random(q.shape) < 0.5, np.inf, -np.inf))
    last_bits = np.nextafter(last_bits, np.sign(last_bits) * np.inf)  # up to 2 ulp
    assert compare_logs(ref, _joint_log(tmp_path / "ulp.mcap", last_bits)) == ""
    moved = q.copy()
    moved[7, 3] += 1e-6
    why = compare_logs(ref, _joint_log(tmp_path / "moved.mcap", moved))
    assert "message 8" in why and "position" in why
    assert "counts differ" in compare_logs(ref, _joint_log(tmp_path / "short.mcap", q[:-1]))


def test_samples_stay_small():
    total = sum(p.stat().st_size for p in SAMPLE_DIR.rglob("*") if p.is_file())
    assert total <= 20 * 1024 * 1024


def test_sample_logs_command_refuses_a_folder_that_is_not_samples(tmp_path, capsys):
    from entry import run

    (tmp_path / "mine.txt").write_text("keep")
    code, _, err = run(capsys, "sample-logs", "-o", tmp_path)
    assert code == 2 and "not a sample_logs folder" in err
    assert (tmp_path / "mine.txt").read_text() == "keep" and len(list(tmp_path.iterdir())) == 1
