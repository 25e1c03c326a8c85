"""``headadapt batch``: 2 demonstration sets x 3 head tracks on a local pool (a worker killed
mid-run) and on a Dask LocalCluster, each output equal to the single commands'; a resumed run
that redoes only what changed; bad manifests refused before any job starts."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from entry import run
from logcompare import compare_logs
from test_logs_samples import make_recording, write_recording, write_track_csv

from headadapt_cli.cli import main

#: outputs of the single commands and of a batch agree to this (the same computation: only a
#: different order of work on another process could round otherwise, and it does not)
TOL = 1e-12
SETS = {"book": 3.0, "bottle": 2.6}  # demonstration set -> duration of its logs [s]
TRACKS = {"a": 0.3, "b": 0.7, "c": 1.1, "d": 0.5}  # head-track file -> head offset [s]
#: the tracks adapted against each set (``c`` only against book, ``d`` only against bottle)
USES = {"book": ("a", "b", "c"), "bottle": ("a", "b", "d")}
# (the tiny synthetic scene has no body below its head in mind: the person check is off)
ADAPT_OPTIONS = ("--no-plots", "--rate", "20", "--control-rate", "10", "--allow-unreachable",
                 "--no-person-check")

MANIFEST = """\
# two demonstration sets, three head tracks each, and one track that cannot be read
[ingest]
head-topic = "/head_pose"

[adapt]
no-plots = true
no-person-check = true
rate = 20
control_rate = 10
allow-unreachable = true

[demos.book]
logs = ["logs/book_*.bag"]

[demos.bottle]
logs = ["logs/bottle_00.bag", "logs/bottle_01.bag"]
index = { beta = 0.1 }
{tracks}
[[tracks]]
name = "broken"
demos = "bottle"
head_track = "tracks/broken.csv"
"""
TRACK = """
[[tracks]]
name = "{demos}-{track}"
demos = "{demos}"
head_track = "tracks/{track}.csv"
"""


def _manifest() -> str:
    tracks = "".join(TRACK.format(demos=d, track=t) for d in SETS for t in USES[d])
    return MANIFEST.replace("{tracks}", tracks)


def _book_manifest() -> str:
    """The book set and its tracks alone (ingest, index, 3 adapt jobs)."""
    return (MANIFEST.split("[demos.bottle]")[0]
            + "".join(TRACK.format(demos="book", track=t) for t in USES["book"]))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    (d / "logs").mkdir()
    (d / "tracks").mkdir()
    for name, duration in SETS.items():
        for i in range(2):
            write_recording(d / "logs" / f"{name}_0{i}.bag", "ros1-bag",
                            make_recording(duration_s=duration + 0.4 * i))
    for track, offset in TRACKS.items():
        write_track_csv(d / "tracks" / f"{track}.csv",
                        make_recording(duration_s=1.6, head_offset_s=offset))
    (d / "tracks" / "broken.csv").write_text("time,x,y,z,qx,qy,qz,qw\n0,abc,0,0,0,0,0,1\n")
    (d / "lab.toml").write_text(_manifest())
    (d / "book.toml").write_text(_book_manifest())
    return d


def _batch(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "headadapt_cli", "batch", *map(str, args)],
                          capture_output=True, text=True, **kwargs)


def _batch_on_a_terminal(*args):
    """``headadapt batch ARGS`` with its stderr on a pseudo-terminal: (exit code, stdout, what
    the terminal showed)."""
    import pty
    import threading

    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "headadapt_cli", "batch", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=slave, text=True)
    os.close(slave)
    shown = []

    def read():
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:  # the terminal's other side closed
                return
            if not chunk:
                return
            shown.append(chunk)

    reader = threading.Thread(target=read)
    reader.start()
    stdout, _ = proc.communicate(timeout=300)
    reader.join(10)
    os.close(master)
    return proc.returncode, stdout, b"".join(shown).decode(errors="replace")


def _record(outdir: Path) -> dict:
    return json.loads((outdir / "batch.json").read_text())["jobs"]


@pytest.fixture(scope="module")
def singles(inputs, tmp_path_factory):
    """The book set's outputs written by the single commands, laid out as a batch lays them."""
    out = tmp_path_factory.mktemp("singles")
    logs = sorted((inputs / "logs").glob("book_*.bag"))
    assert _cli("ingest", *logs, "-o", out / "demos/book.parquet", "--head-topic", "/head_pose")
    assert _cli("index", out / "demos/book.parquet", "-o", out / "index/book.index")
    for t in USES["book"]:
        assert _cli("adapt", out / "index/book.index", inputs / f"tracks/{t}.csv", "-o",
                    out / f"runs/book-{t}", *ADAPT_OPTIONS)
    return out


def _cli(*args) -> bool:
    """``headadapt ARGS`` in this process; True when it exits 0."""
    with pytest.raises(SystemExit) as exit_:
        main([str(a) for a in args])
    return exit_.value.code == 0


def _kill_a_running_job(out: Path, proc: subprocess.Popen) -> str | None:
    """SIGKILL the worker process of the first adapt job seen running (its log names its PID);
    the job's id, or ``None`` if the batch ended first."""
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        for log in sorted((out / "logs").glob("adapt-*.log")):
            text = log.read_text()
            found = re.search(r"attempt 1, run \w+, pid (\d+) ", text)
            if found and "\n== done" not in text and "failed" not in text:
                os.kill(int(found[1]), signal.SIGKILL)
                return log.stem.replace("adapt-", "adapt:", 1)
        time.sleep(0.02)
    return None


def _batch_killing_a_worker(manifest: Path, out: Path, *args: str):
    proc = subprocess.Popen([sys.executable, "-m", "headadapt_cli", "batch", str(manifest),
                             "-o", str(out), "--json", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = _kill_a_running_job(out, proc)
    stdout, stderr = proc.communicate(timeout=300)
    return out, proc.returncode, json.loads(stdout), stderr, killed


@pytest.fixture(scope="module")
def local_run(inputs, tmp_path_factory):
    """The manifest on 2 local processes; the worker of the first adapt job seen running is
    killed (SIGKILL) mid-job."""
    return _batch_killing_a_worker(inputs / "lab.toml", tmp_path_factory.mktemp("local") / "out",
                                   "--jobs", "2")


def _mcap_layout(path: Path) -> list[tuple[str, int, int]]:
    """(topic, log time, size) of every message, undecoded."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, len(m.data))
                for _, ch, m in make_reader(f).iter_messages(log_time_order=True)]


def _same(a: Path, b: Path, root_a: Path, root_b: Path, decode_mcap: bool = True) -> None:
    """``a`` (a file or directory) holds what ``b`` holds: every entry, numbers within TOL,
    paths naming ``root_a`` read as ``root_b``. An MCAP is decoded and compared message by
    message (``decode_mcap``), else by its messages' topics, stamps and sizes (its numbers are
    those of trajectory.parquet, compared beside it)."""
    def norm(obj):
        if isinstance(obj, str):
            return obj.replace(str(root_a), str(root_b))
        if isinstance(obj, dict):
            return {norm(k): norm(v) for k, v in obj.items()}
        if isinstance(obj, list):
            return [norm(v) for v in obj]
        return obj

    def close(x, y, where):
        if isinstance(x, float) or isinstance(y, float):
            assert x == pytest.approx(y, rel=TOL, abs=TOL, nan_ok=True), where
        elif isinstance(x, dict):
            assert sorted(x) == sorted(y), where
            for k in x:
                close(x[k], y[k], f"{where}.{k}")
        elif isinstance(x, list):
            assert len(x) == len(y), where
            for i, (u, v) in enumerate(zip(x, y)):
                close(u, v, f"{where}[{i}]")
        else:
            assert x == y, where

    if a.is_dir():
        entries = sorted(p.relative_to(a) for p in a.rglob("*"))
        assert entries == sorted(p.relative_to(b) for p in b.rglob("*"))
        for e in entries:
            if (a / e).is_file():
                _same(a / e, b / e, root_a, root_b, decode_mcap)
        return
    where = str(a)
    if a.suffix == ".parquet":
        import pyarrow.parquet as pq

        close(norm({k.decode(): v.decode() for k, v in pq.read_metadata(a).metadata.items()
                    if k.startswith(b"headadapt")}),
              {k.decode(): v.decode() for k, v in pq.read_metadata(b).metadata.items()
               if k.startswith(b"headadapt")}, where)
        x, y = pd.read_parquet(a), pd.read_parquet(b)
        pd.testing.assert_frame_equal(x, y, rtol=TOL, atol=TOL)
    elif a.suffix == ".index":
        with np.load(a) as x, np.load(b) as y:
            assert sorted(x.files) == sorted(y.files)
            for k in x.files:
                if k == "meta":
                    close(norm(json.loads(str(x[k]))), json.loads(str(y[k])), f"{where}:meta")
                else:
                    np.testing.assert_allclose(x[k], y[k], rtol=TOL, atol=TOL, err_msg=k)
    elif a.suffix == ".json" or a.name == ".headadapt":
        close(norm(json.loads(a.read_text())), json.loads(b.read_text()), where)
    elif a.suffix == ".csv":
        x, y = pd.read_csv(a), pd.read_csv(b)
        pd.testing.assert_frame_equal(x, y, rtol=TOL, atol=TOL)
    elif a.suffix == ".mcap" and decode_mcap:
        assert compare_logs(a, b, rel=TOL) == ""
    elif a.suffix == ".mcap":
        assert _mcap_layout(a) == _mcap_layout(b)
    else:
        assert a.read_bytes() == b.read_bytes(), where


def _outputs(demos: str) -> list[str]:
    return [f"demos/{demos}.parquet", f"index/{demos}.index",
            *[f"runs/{demos}-{t}" for t in USES[demos]]]


def test_local_pool_runs_every_job_retries_the_killed_one_and_names_the_failure(local_run):
    out, code, result, stderr, killed = local_run
    assert killed is not None, "no adapt job was seen running"
    assert code == 6
    jobs = {j["id"]: j for j in result["jobs"]}
    assert len(jobs) == 2 * 2 + 2 * 3 + 1
    assert jobs["adapt:broken"]["status"] == "failed"
    assert jobs["adapt:broken"]["exit_code"] == 1
    assert "broken.csv: row 1, column x: 'abc' is not a number" in jobs["adapt:broken"]["error"]
    assert {j["status"] for i, j in jobs.items() if i != "adapt:broken"} == {"done"}
    assert jobs[killed]["attempts"] == 2
    assert f"{killed}: its worker (PID" in stderr and "died (signal SIGKILL)" in stderr
    assert ("headadapt: error: 1 of 11 job(s) failed: adapt:broken (exit 1, "
            f"{out / 'logs' / 'adapt-broken.log'})") in stderr
    assert "11/11" not in stderr  # no progress bar without a terminal
    assert result["counts"] == {"done": 10, "skipped": 0, "failed": 1, "blocked": 0}
    assert all(j["time_s"] > 0 for j in jobs.values())
    log = (out / "logs" / f"{killed.replace(':', '-')}.log").read_text()
    assert re.search(r"attempt 1, run (\w+), pid \d+ .*attempt 2, run \1, pid ", log, re.S)
    assert log.endswith("s\n")
    assert not list(out.rglob("*.tmp-part")) and not list(out.rglob(".*.lock"))
    assert not (out / "runs" / "broken").exists()


def test_each_output_equals_the_single_commands(local_run, singles):
    out = local_run[0]
    for i, rel in enumerate(_outputs("book")):
        _same(out / rel, singles / rel, out, singles, decode_mcap=i == 2)


@pytest.fixture(scope="module")
def dask_run(inputs, singles, tmp_path_factory):
    """The manifest on a LocalCluster of 2 worker processes (1 thread each) listening on
    loopback TCP, the batch a client in a process of its own; the worker process of the first
    adapt job seen running is killed (SIGKILL) mid-job (its nanny starts another). The workers
    are forked from this process, where ``singles`` loaded the libraries and compiled kernels,
    instead of spawned: their preparation is then a fraction of a second."""
    distributed = pytest.importorskip("distributed")
    import dask

    out = tmp_path_factory.mktemp("dask") / "out"
    with dask.config.set({"distributed.worker.multiprocessing-method": "fork"}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  protocol="tcp", host="127.0.0.1", dashboard_address=None,
                                  worker_dashboard_address=None, silence_logs=40) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        return _batch_killing_a_worker(inputs / "book.toml", out, "--scheduler",
                                       cluster.scheduler_address)


def test_a_dask_worker_killed_mid_job_the_job_runs_again_elsewhere(dask_run, singles):
    out, code, result, stderr, killed = dask_run
    assert killed is not None, "no adapt job was seen running"
    assert code == 0, stderr
    jobs = {j["id"]: j for j in result["jobs"]}
    assert sorted(jobs) == ["adapt:book-a", "adapt:book-b", "adapt:book-c", "index:book",
                            "ingest:book"]
    assert {j["status"] for j in jobs.values()} == {"done"}
    assert jobs[killed]["attempts"] == 2
    assert [i for i, j in jobs.items() if j["attempts"] != 1] == [killed]
    assert f"job {killed}: its worker on the cluster died mid-job; run again (attempt 2)" \
        in stderr
    log = (out / "logs" / f"{killed.replace(':', '-')}.log").read_text()
    first, second = re.findall(r"attempt (\d), run (\w+), pid (\d+) ", log)
    assert first[:2] == ("1", second[1]) and second[0] == "2" and first[2] != second[2]
    assert log.endswith("s\n") and log.count("\n== done") == 1
    for i, rel in enumerate(_outputs("book")):
        _same(out / rel, singles / rel, out, singles, decode_mcap=i == 2)
    assert not list(out.rglob("*.tmp-part"))


def test_a_rerun_redoes_only_what_changed(local_run, inputs):
    out = local_run[0]
    before = _record(out)
    joints_c = (out / "runs/book-c/joints.csv").read_bytes()
    # one head track's content changes, one track's options change, a report is added
    write_track_csv(inputs / "tracks" / "c.csv", make_recording(duration_s=1.6, head_offset_s=0.9))
    text = _manifest().replace('name = "bottle-b"', 'name = "bottle-b"\nadapt = { task = "book" }')
    (inputs / "lab2.toml").write_text(text + '\n[report]\nfail-on = ["no_such_metric>1"]\n')
    code, stdout, terminal = _batch_on_a_terminal(inputs / "lab2.toml", "-o", out, "--json")
    assert code == 6
    assert "batch" in terminal and "12/12" in terminal  # the progress bar, on a terminal only
    jobs = {j["id"]: j for j in json.loads(stdout)["jobs"]}
    redone = sorted(i for i, j in jobs.items() if j["status"] != "skipped")
    assert redone == ["adapt:book-c", "adapt:bottle-b", "adapt:broken", "report"]
    assert jobs["adapt:book-c"]["status"] == jobs["adapt:bottle-b"]["status"] == "done"
    assert jobs["adapt:broken"]["status"] == "failed"  # a failed job is tried again
    assert jobs["report"]["status"] == "failed" and jobs["report"]["exit_code"] == 2
    assert "unknown metric(s) no_such_metric" in jobs["report"]["error"]
    after = _record(out)
    assert after["adapt:book-c"]["key"] != before["adapt:book-c"]["key"]
    assert after["adapt:book-a"] == before["adapt:book-a"]
    assert (out / "runs/book-c/joints.csv").read_bytes() != joints_c
    assert json.loads((out / "runs/bottle-b/summary.json").read_text())["settings"]["task"] \
        == "book"
    broken = Path(jobs["adapt:broken"]["log"]).read_text()  # this run's log, replacing the last
    assert broken.count("== headadapt batch: job") == 1 and broken.count("== failed") == 1
    assert f"adapt:broken (exit 1, {jobs['adapt:broken']['log']})" in terminal
    log = (out / "logs" / "report.log").read_text()  # the report over the runs done
    assert "runs/book-a" in log and "runs/bottle-d" in log and "runs/broken" not in log


BAD = [
    ("[demos.book]\nlogs = [\"logs/book_*.bag\"]\ncolour = 3\n", 2,
     "lab.toml: line 3, demos.book.colour: unknown key; expected one of index, ingest, logs"),
    ("[demos.book]\nlogs = [\"logs/book_00.bag\", \"logs/none.bag\"]\n", 1,
     "lab.toml: line 2, demos.book.logs: no such file: "),
    ("[demos.book]\nlogs = [\"logs/book_*.bag\"]\n\n[[tracks]]\nname = \"a\"\ndemos = \"book\"\n"
     "head_track = \"tracks/a.csv\"\n\n[[tracks]]\nname = \"a\"\ndemos = \"book\"\n"
     "head_track = \"tracks/b.csv\"\n", 2,
     "lab.toml: line 10, tracks[2].name: duplicate track name 'a' (also at line 5)"),
    ("[demos.book]\nlogs = [\"logs/book_*.bag\"]\n[[tracks]]\nname = \"a\"\ndemos = \"book\"\n"
     "head_track = \"tracks/a.csv\"\n[tracks.adapt]\nrate = 20\nheadtopic = \"/h\"\n", 2,
     "lab.toml: line 9, tracks[1].adapt.headtopic: not an option of `headadapt adapt`"),
    ("[demos.book]\nlogs = [\"logs/book_*.bag\"]\ningest = { arm = \"middle\" }\n", 2,
     "lab.toml: line 3, demos.book.ingest.arm: Invalid value for '--arm': 'middle' is not one"),
    ("[demos.book]\nlogs = [\"logs/book_*.bag\"]\n[demos.book]\nlogs = []\n", 2,
     "lab.toml: line 3: not valid TOML: Cannot declare ('demos', 'book') twice"),
]


@pytest.mark.parametrize("text, code, message", BAD,
                         ids=["unknown-key", "missing-file", "duplicate-name", "unknown-option",
                              "bad-value", "duplicate-set"])
def test_a_bad_manifest_is_refused_before_any_job(inputs, tmp_path, capsys, text, code,
                                                  message):
    manifest = inputs / "bad" / "lab.toml"
    manifest.parent.mkdir(exist_ok=True)
    for sub in ("logs", "tracks"):
        if not (manifest.parent / sub).exists():
            (manifest.parent / sub).symlink_to(inputs / sub)
    manifest.write_text(text)
    got, out, err = run(capsys, "batch", manifest, "-o", tmp_path / "out")
    assert got == code
    assert err.startswith("headadapt: error: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_scheduler_and_jobs_do_not_go_together(inputs, tmp_path, capsys):
    code, _, err = run(capsys, "batch", inputs / "lab.toml", "-o", tmp_path / "o", "--jobs", "2",
                       "--scheduler", "tcp://127.0.0.1:1")
    assert code == 2 and "--jobs is for the local pool" in err
    assert not (tmp_path / "o").exists()


def _callbacks(quieten: bool) -> tuple[bool, float, float]:
    """In a Dask task: whether the worker's profiler runs, and the periods [ms] of its tick and
    memory monitor (inside ``_worker_quietened`` if ``quieten``), once the worker's event loop
    has run what the task queued there."""
    import threading

    import distributed

    from headadapt_cli.batch.cluster import _worker_quietened

    worker = distributed.get_worker()
    with _worker_quietened() if quieten else contextlib.nullcontext():
        seen = threading.Event()
        worker.loop.add_callback(seen.set)  # after the change: the loop runs them in order
        assert seen.wait(10)
        pcs = worker.periodic_callbacks
        return (pcs["profile"].is_running(), pcs["tick"].callback_time,
                pcs["memory_monitor"].callback_time)


@pytest.mark.parametrize("threads", [1, 2])
def test_a_job_quietens_a_one_thread_dask_worker_and_puts_it_back(threads):
    """Dask's defaults on the worker (profiler on, tick 20 ms, memory monitor 100 ms): during a
    job on a one-thread worker the profiler is stopped and both monitors run each second; after
    it, all as before. A worker of more threads runs other tasks beside it: left alone."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=threads, processes=False,
                                  dashboard_address=None, silence_logs=40,
                                  memory_limit="4GiB") as cluster, \
            distributed.Client(cluster) as client:
        during = client.submit(_callbacks, True, pure=False).result()
        after = client.submit(_callbacks, False, pure=False).result()
    assert after == (True, 20, 100)
    assert during == ((True, 20, 100) if threads != 1 else (False, 1000, 1000))


def test_the_cluster_settings_as_environment_variables_dask_reads():
    """The README's variables for ``dask scheduler`` / ``dask worker``, read back by Dask as
    :data:`CLUSTER_SETTINGS`."""
    pytest.importorskip("distributed")
    import dask.config

    from headadapt_cli.batch.cluster import CLUSTER_SETTINGS, settings_environment

    env = settings_environment()
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for name, value in env.items():
        assert f"{name}={value}" in readme
    read = dask.config.collect_env(env)
    for key, value in CLUSTER_SETTINGS.items():
        node = read
        for part in key.split("."):
            node = node[part.replace("-", "_")] if part.replace("-", "_") in node else node[part]
        assert node == value, key


def test_jobs_start_longest_first_by_their_time_in_the_record(inputs, tmp_path):
    """A record from an earlier batch (no job done with the same key: every job runs again): of
    the adapt jobs, the one never timed starts first, then the longest."""
    from headadapt_cli.batch.jobs import RECORD_SCHEMA

    out = tmp_path / "out"
    out.mkdir()
    times = {"adapt:book-a": 0.2, "adapt:book-b": 0.9}  # book-c: never timed
    (out / "batch.json").write_text(json.dumps({
        "schema": RECORD_SCHEMA, "manifest": str(inputs / "book.toml"),
        "jobs": {job: {"status": "done", "time_s": t} for job, t in times.items()}}))
    proc = _batch(inputs / "book.toml", "-o", out, "--jobs", "1", "--json", timeout=300)
    assert proc.returncode == 0, proc.stderr
    jobs = json.loads(proc.stdout)["jobs"]
    assert {j["status"] for j in jobs} == {"done"}
    started = sorted((j["started"], j["id"]) for j in jobs)
    assert [i for _, i in started] == ["ingest:book", "index:book", "adapt:book-c",
                                       "adapt:book-b", "adapt:book-a"]
