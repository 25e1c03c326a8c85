"""The committed sample_logs/ are what `make sample-logs` writes, message for message.

Messages are compared rather than files, so that a newer container library writing other
framing (a version string, chunk layout) does not count as a change of the samples; rendered
images are compared by count and stamps (their float32 ray casting may round differently on
another numpy build), everything else bit for bit.
"""

import hashlib
from pathlib import Path

import pytest

from headadapt_cli.sim.samples import SAMPLES
from headadapt_cli.sim.simulate import simulate

SAMPLE_DIR = Path(__file__).resolve().parents[1] / "sample_logs"


def digest(path: Path) -> str:
    """SHA-256 over every message's topic, log time and serialised bytes."""
    from headadapt_cli.logs import open_log

    h = hashlib.sha256()
    with open_log(path) as log:
        for m in log.raw_messages():
            h.update(m.topic.encode())
            h.update(int(m.log_time_ns).to_bytes(8, "little"))
            if not m.topic.startswith("/camera/"):
                h.update(bytes(m.data))
    return h.hexdigest()


@pytest.mark.parametrize("task", sorted(SAMPLES))
def test_committed_samples_regenerate_identically(task, tmp_path):
    manifest = simulate(tmp_path / task, SAMPLES[task])
    for f in manifest["files"]:
        committed = SAMPLE_DIR / task / f["path"]
        assert committed.exists(), f"{committed} missing: run make sample-logs"
        assert digest(tmp_path / task / f["path"]) == digest(committed), f["path"]


def test_samples_stay_small():
    total = sum(p.stat().st_size for p in SAMPLE_DIR.rglob("*") if p.is_file())
    assert total <= 20 * 1024 * 1024
