"""Output ownership, one writer per output, signals: the real commands on real files.

``--force`` replaces only what headadapt wrote; an output that is, contains or lies inside an input
is refused; a second run on a locked output fails at once naming the PID; SIGINT/SIGTERM leave
nothing of the unfinished run; odd output paths are refused before any work.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from entry import run_main
from scenario import make_demos, moving_head_track

from headadapt_cli import atomic
from headadapt_cli.atomic import ADAPT_RUN, STAMP_NAME, atomic_dir, claim_output
from headadapt_cli.errors import UsageError
from headadapt_cli.headtrack import clean_head_track, write_head_track
from headadapt_cli.index import INDEX, build_index, read_index, write_index
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.model import write_demoset

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
BAG = ROOT / "sample_logs" / "book" / "demos" / "book-demo0.bag"


def run_cli(*args):
    """The command through the real entry point in this process: a process start-up costs
    more than most of these runs (signals and concurrent runs use :func:`start_cli`)."""
    return run_main(*args)


def start_cli(*args, cwd=ROOT, blocked=()):
    """The command in a process of its own, started with the signals ``blocked`` (a parent's
    mask is inherited through exec)."""
    return subprocess.Popen([sys.executable, "-m", "headadapt_cli", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd,
                            env=ENV, preexec_fn=(lambda: signal.pthread_sigmask(
                                signal.SIG_BLOCK, set(blocked))) if blocked else None)


def leftovers(folder: Path) -> list[str]:
    """Temporary outputs, locks and set-aside old outputs in ``folder``."""
    return sorted(p.name for p in folder.iterdir()
                  if p.name.endswith((".tmp-part", ".lock")) or ".old-" in p.name)


def wait_for(folder: Path, pattern: str, proc: subprocess.Popen) -> bool:
    """Poll until ``folder`` holds a ``pattern`` entry (True) or ``proc`` ended (False); a lock
    counts once it is taken (it names its holder's PID)."""
    while proc.poll() is None:
        for p in folder.glob(pattern):
            if not p.name.endswith(".lock") or p.read_text().strip() == str(proc.pid):
                return True
        time.sleep(0.002)
    return False


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """demos.parquet, demos.index and track.csv in a folder of their own."""
    d = tmp_path_factory.mktemp("inputs")
    demos = make_demos(ArmKinematics("left"), 2)
    write_demoset(d / "demos.parquet", demos)
    write_index(d / "demos.index", build_index(demos))
    t, T = moving_head_track(duration_s=6.0)
    write_head_track(d / "track.csv", clean_head_track(t, T, "track"))
    return d


def adapt(inputs, out, *extra):
    return run_cli("adapt", inputs / "demos.index", inputs / "track.csv", "-o", out,
                   "--no-plots", *extra)


@pytest.fixture(scope="module")
def adapted(inputs, tmp_path_factory):
    """One adapt run (no plots) on ``inputs``: copied where a test needs a previous run."""
    out = tmp_path_factory.mktemp("adapted") / "run"
    r = adapt(inputs, out)
    assert r.returncode == 0, r.stderr
    return out


def stamp(out: Path) -> dict:
    return json.loads((out / STAMP_NAME).read_text())


# --- ownership -----------------------------------------------------------------------------------


def test_force_refuses_a_directory_holding_a_foreign_file(inputs, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "important.txt").write_text("k\n")
    r = adapt(inputs, out, "--force")
    assert r.returncode == 2, r.stderr
    assert "important.txt" in r.stderr and "did not write" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["important.txt"]
    assert (out / "important.txt").read_text() == "k\n"
    assert leftovers(tmp_path) == []


def test_force_replaces_a_previous_run_only_while_it_holds_only_its_files(inputs, adapted,
                                                                         tmp_path):
    out = tmp_path / "run"
    shutil.copytree(adapted, out)                            # a previous run
    first = stamp(out)
    assert first["command"] == "adapt" and "joints.csv" in first["files"]
    assert sorted(p.name for p in out.iterdir()) == sorted([STAMP_NAME, *first["files"]])
    r = adapt(inputs, out)                                   # no --force: refused, unchanged
    assert r.returncode == 2 and "output exists (use --force" in r.stderr
    r = run_cli("adapt", inputs / "demos.index", inputs / "track.csv", "-o", out, "--force")
    assert r.returncode == 0, r.stderr                       # replaced, now with plots
    assert "joints.png" in stamp(out)["files"] and (out / "joints.png").exists()
    assert adapt(inputs, out, "--force").returncode == 0      # the plots were its own: gone
    assert not (out / "joints.png").exists() and stamp(out)["files"] == first["files"]
    (out / "notes").mkdir()                                  # a folder of the user's
    r = adapt(inputs, out, "--force")
    assert r.returncode == 2 and "notes" in r.stderr and (out / "notes").is_dir()
    assert leftovers(tmp_path) == []


@pytest.fixture(scope="module")
def report_dir(adapted, tmp_path_factory):
    """An adapt run and a report on it (rendering a report takes a while: made once)."""
    d = tmp_path_factory.mktemp("report")
    shutil.copytree(adapted, d / "run")
    r = run_cli("report", d / "run", "-o", d / "rep")
    assert r.returncode == 0, r.stderr
    return d


def test_force_refuses_a_directory_of_another_command(inputs, report_dir, tmp_path):
    rep = tmp_path / "rep"
    shutil.copytree(report_dir / "rep", rep)
    r = adapt(inputs, rep, "--force")
    assert r.returncode == 2 and "written by `headadapt report`" in r.stderr
    assert (rep / "index.html").exists() and stamp(rep)["command"] == "report"


def test_output_that_contains_the_inputs_is_refused(inputs, tmp_path):
    d = tmp_path / "work"
    shutil.copytree(inputs, d)
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    for out in (d, tmp_path):                                # the inputs' folder and its parent
        r = adapt(d, out, "--force")
        assert r.returncode == 2 and "contains the input" in r.stderr, r.stderr
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before
    r = adapt(d, d / "demos.index" / "run", "--force")       # under an input file
    assert r.returncode == 2 and "not a directory" in r.stderr


def test_output_that_is_an_input_is_refused(inputs, tmp_path):
    bag = tmp_path / "demo.bag"
    shutil.copyfile(BAG, bag)
    r = run_cli("ingest", bag, "-o", bag, "--force")
    assert r.returncode == 2 and "is the input" in r.stderr, r.stderr
    assert bag.read_bytes() == BAG.read_bytes()
    parquet = tmp_path / "x.parquet"
    shutil.copyfile(inputs / "demos.parquet", parquet)
    r = run_cli("index", parquet, "-o", parquet, "--force")
    assert r.returncode == 2 and "is the input" in r.stderr
    assert parquet.read_bytes() == (inputs / "demos.parquet").read_bytes()
    link = tmp_path / "link.parquet"                         # through a symbolic link too
    link.symlink_to(parquet)
    r = run_cli("index", link, "-o", parquet, "--force")
    assert r.returncode == 2 and "is the input" in r.stderr
    assert leftovers(tmp_path) == []


def test_force_replaces_a_file_only_of_its_own_kind(inputs, tmp_path):
    track = tmp_path / "track.csv"
    shutil.copyfile(inputs / "track.csv", track)
    r = run_cli("index", inputs / "demos.parquet", "-o", track, "--force")
    assert r.returncode == 2 and "not an index headadapt wrote" in r.stderr
    assert track.read_bytes() == (inputs / "track.csv").read_bytes()
    notes = tmp_path / "notes.parquet"
    notes.write_text("my notes\n")
    r = run_cli("ingest", BAG, "-o", notes, "--force")
    assert r.returncode == 2 and "not a demonstration set headadapt wrote" in r.stderr
    assert notes.read_text() == "my notes\n"
    index = tmp_path / "x.index"                             # an index over an index: replaced
    assert run_cli("index", inputs / "demos.parquet", "-o", index).returncode == 0
    r = run_cli("index", inputs / "demos.parquet", "-o", index, "--force", "--k", "2")
    assert r.returncode == 0, r.stderr
    assert read_index(index).knn_k == 2
    assert leftovers(tmp_path) == []


def test_report_force_replaces_its_own_report_only(report_dir, tmp_path):
    run, rep = tmp_path / "run", tmp_path / "rep"
    shutil.copytree(report_dir / "run", run)
    shutil.copytree(report_dir / "rep", rep)
    assert "metrics.json" in stamp(rep)["files"]
    (rep / "mine.html").write_text("x")
    r = run_cli("report", run, "-o", rep, "--force")
    assert r.returncode == 2 and "mine.html" in r.stderr and (rep / "mine.html").exists()
    r = run_cli("report", run, "-o", run / "rep", "--force")   # inside its input
    assert r.returncode == 2 and "lies inside the input" in r.stderr
    assert (rep / "metrics.json").exists() and not (run / "rep").exists()
    assert leftovers(tmp_path) == []
    # once the user's file is gone, --force replaces the report (a new directory in its place,
    # nothing left beside): test_report.py's test_cli_passing_checks_exit_0_and_force_replaces
    # (drawing a report costs about 25 s of CPU)


# --- odd output paths, before any work -----------------------------------------------------------


def test_odd_output_paths_are_refused_before_any_work(inputs, tmp_path, monkeypatch):
    missing = tmp_path / "missing.index"        # never read: the output is refused first
    cases = {
        ".": "current directory",
        "..": "current directory",
        "dangling": "dangling symbolic link",
        "link": "a symbolic link (to ",
        "file.txt/run": "not a directory",
        "/proc/headadapt-run": "cannot write in /proc",
    }
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    (tmp_path / "file.txt").write_text("x")
    monkeypatch.chdir(tmp_path)
    for out, message in cases.items():
        r = run_cli("adapt", missing, inputs / "track.csv", "-o", out, "--force")
        assert r.returncode == 2 and message in r.stderr, (out, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling", "file.txt", "link",
                                                          "real"]
    assert list((tmp_path / "real").iterdir()) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_read_only_output_directory_is_refused_before_any_work(inputs, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        r = run_cli("adapt", tmp_path / "missing.index", inputs / "track.csv", "-o", ro / "run")
        assert r.returncode == 2 and "cannot write in" in r.stderr, r.stderr
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


def test_force_over_a_symbolic_link_leaves_link_and_target(inputs, adapted, tmp_path):
    target = tmp_path / "target"
    shutil.copytree(adapted, target)                         # a run headadapt wrote
    files = sorted(p.name for p in target.iterdir())
    link = tmp_path / "out"
    link.symlink_to(target)
    r = adapt(inputs, link, "--force")
    assert r.returncode == 2 and "symbolic link" in r.stderr
    assert link.is_symlink() and sorted(p.name for p in target.iterdir()) == files
    assert leftovers(tmp_path) == []


# --- one writer per output -----------------------------------------------------------------------

HOLDER = """
import sys
from headadapt_cli.atomic import ADAPT_RUN, claim_output
claim_output(sys.argv[1], kind=ADAPT_RUN, force=False)
print("locked", flush=True)
sys.stdin.read()
"""


def test_second_run_on_a_locked_output_fails_at_once_naming_the_pid(inputs, tmp_path):
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, out], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, cwd=ROOT, env=ENV)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert (tmp_path / ".out.lock").read_text().strip() == str(holder.pid)
        r = adapt(inputs, out, "--force")
        assert r.returncode == 2, r.stderr
        assert f"being written by another headadapt run (PID {holder.pid})" in r.stderr
        assert not out.exists()
    finally:
        holder.stdin.close()
        holder.wait(30)
    assert leftovers(tmp_path) == []                         # the holder removed its lock
    assert adapt(inputs, out).returncode == 0


def test_a_stale_lock_file_does_not_block(inputs, tmp_path):
    (tmp_path / ".out.lock").write_text("999999\n")          # left by a run killed with -9
    r = adapt(inputs, tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert leftovers(tmp_path) == []


def test_two_runs_started_together_one_writes_the_other_is_refused(inputs, tmp_path):
    out = tmp_path / "out"
    procs = [start_cli("adapt", inputs / "demos.index", inputs / "track.csv", "-o", out,
                       "--no-plots") for _ in range(2)]
    results = [(p.wait(120), *p.communicate()) for p in procs]
    codes = sorted(code for code, _, _ in results)
    assert codes == [0, 2], results
    (loser,) = [err for code, _, err in results if code == 2]
    assert "being written by another headadapt run (PID" in loser or "output exists" in loser
    assert sorted(p.name for p in out.iterdir()) == sorted([STAMP_NAME, *stamp(out)["files"]])
    assert leftovers(tmp_path) == []


def test_the_final_rename_never_replaces_a_path_that_appeared(tmp_path):
    out = tmp_path / "run"
    claim_output(out, kind=ADAPT_RUN, force=False)
    out.mkdir()                                             # another program, meanwhile
    with pytest.raises(UsageError, match="appeared while this run was writing"):
        with atomic_dir(out, kind=ADAPT_RUN) as tmp:
            (tmp / "joints.csv").write_text("new\n")
    assert out.is_dir() and list(out.iterdir()) == []
    index = tmp_path / "x.index"
    claim_output(index, kind=INDEX, force=True)
    index.write_text("theirs\n")
    demos = make_demos(ArmKinematics("left"), 1)
    with pytest.raises(UsageError, match="appeared while this run was writing"):
        write_index(index, build_index(demos))
    assert index.read_text() == "theirs\n"
    assert leftovers(tmp_path) == []


def test_a_library_call_that_fails_releases_its_claim(tmp_path):
    from headadapt_cli.errors import SchemaError
    from headadapt_cli.pipeline import build_index_file

    bad = tmp_path / "bad.parquet"
    bad.write_text("not parquet\n")
    with pytest.raises(SchemaError):
        build_index_file([bad], tmp_path / "x.index", 0.1, 1)
    assert leftovers(tmp_path) == [] and not (tmp_path / "x.index").exists()


def test_replacing_without_renameat2_leaves_no_old_copy(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic, "_renameat2", None)
    out = tmp_path / "run"
    for text in ("one\n", "two\n"):
        with atomic_dir(out, force=True, kind=ADAPT_RUN) as tmp:
            (tmp / "joints.csv").write_text(text)
    assert (out / "joints.csv").read_text() == "two\n"
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileExistsError):                    # not onto an empty directory either
        atomic.rename_noreplace(out, empty)
    assert leftovers(tmp_path) == []


# --- signals -------------------------------------------------------------------------------------


@pytest.mark.parametrize("sig, code, pattern, blocked", [
    (signal.SIGTERM, 143, ".out.*.tmp-part", ()),   # while the outputs are being written
    # while computing, in a process started with both signals blocked: they still end it
    (signal.SIGINT, 130, ".out.lock", (signal.SIGINT, signal.SIGTERM)),
])
def test_signal_mid_run_leaves_nothing(inputs, tmp_path, sig, code, pattern, blocked):
    out = tmp_path / "out"
    proc = start_cli("adapt", inputs / "demos.index", inputs / "track.csv", "-o", out,
                     blocked=blocked)
    try:
        assert wait_for(tmp_path, pattern, proc), "the run ended before it could be signalled"
        seen = time.monotonic()
        os.kill(proc.pid, sig)            # not Popen.send_signal: it skips a process that ended
        rc = proc.wait(60)
        took = time.monotonic() - seen
    finally:
        proc.kill()
    out, err = proc.communicate()
    assert rc == code, f"exit {rc} {took:.3f} s after the signal; stdout {out!r}; stderr {err!r}"
    assert f"interrupted by {sig.name}" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []                 # no temporary, no lock, no output


def test_sigterm_while_a_report_is_written_leaves_nothing(report_dir, tmp_path):
    proc = start_cli("report", report_dir / "run", "-o", tmp_path / "rep")
    try:
        assert wait_for(tmp_path, ".rep.*.tmp-part", proc)
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(60)
    finally:
        proc.kill()
    assert rc == 143, proc.communicate()[1]
    assert list(tmp_path.iterdir()) == []


def test_force_replaces_only_head_tracks_headadapt_marked(tmp_path):
    """A head track in headadapt's columns that a user wrote is never replaced; one that
    headadapt wrote (CSV attribute, Parquet metadata) is."""
    from headadapt_cli.errors import UsageError
    from headadapt_cli.headtrack import written_by_headadapt

    t, T = moving_head_track(duration_s=1.0)
    track = clean_head_track(t, T, "t")
    users = tmp_path / "users.csv"
    users.write_text("time,x,y,z,qx,qy,qz,qw\n0,1,0,0,0,0,0,1\n")
    assert not written_by_headadapt(users)
    with pytest.raises(UsageError, match="carries no mark"):
        write_head_track_forced(users, track)
    assert users.read_text() == "time,x,y,z,qx,qy,qz,qw\n0,1,0,0,0,0,0,1\n"
    for name in ("ours.csv", "ours.parquet"):
        ours = tmp_path / name
        write_head_track(ours, track)
        assert written_by_headadapt(ours)
        write_head_track_forced(ours, track)      # replaced, no error
        assert written_by_headadapt(ours)


def write_head_track_forced(path, track):
    from headadapt_cli.atomic import claim_output
    from headadapt_cli.headtrack import HEAD_TRACK

    with claim_output(path, kind=HEAD_TRACK, force=True):
        write_head_track(path, track)


def test_a_held_section_waits_for_a_signal_in_a_process_with_threads():
    """The kernel hands a signal blocked in the main thread to another thread, and Python then runs
    the handler in the main thread all the same: the hold must not depend on the mask alone."""
    from headadapt_cli import interrupt
    from headadapt_cli.errors import Interrupted

    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)
    other.start()
    old = interrupt.install()
    finished_inside = False
    try:
        with pytest.raises(Interrupted) as caught:
            with interrupt.held():
                os.kill(os.getpid(), signal.SIGINT)
                t0 = time.monotonic()
                while time.monotonic() - t0 < 0.3:   # Python code runs: the handler's chance
                    pass
                finished_inside = True
        assert finished_inside and caught.value.exit_code == 130
        interrupt.install()                          # a new run
        with pytest.raises(Interrupted):             # outside a held section: at once
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
    finally:
        interrupt.restore(old)
        stop.set()


def test_no_output_is_committed_after_a_signal_a_library_swallowed(tmp_path):
    """C code that checks for signals may clear the exception the handler raised: the run then
    goes on, but its output is never put in place."""
    from headadapt_cli import interrupt
    from headadapt_cli.errors import Interrupted

    old = interrupt.install()
    try:
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
        except Interrupted:
            pass                                      # swallowed, as such a library would
        with pytest.raises(Interrupted) as caught:
            with atomic_dir(tmp_path / "run", kind=ADAPT_RUN) as tmp:
                (tmp / "joints.csv").write_text("q\n")
        assert caught.value.exit_code == 143
    finally:
        interrupt.restore(old)
    assert list(tmp_path.iterdir()) == []
    with atomic_dir(tmp_path / "run", kind=ADAPT_RUN) as tmp:   # a new run commits again
        (tmp / "joints.csv").write_text("q\n")
    assert (tmp_path / "run" / "joints.csv").read_text() == "q\n"


def test_no_output_is_committed_while_a_signal_waits_blocked(tmp_path):
    """A signal blocked in every thread is never handled: the commit still sees it waiting."""
    from headadapt_cli import interrupt
    from headadapt_cli.errors import Interrupted

    old = interrupt.install()
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        signal.pthread_kill(threading.get_ident(), signal.SIGINT)    # pending in this thread
        with pytest.raises(Interrupted) as caught:
            with atomic_dir(tmp_path / "run", kind=ADAPT_RUN) as tmp:
                (tmp / "joints.csv").write_text("q\n")
        assert caught.value.exit_code == 130
        assert list(tmp_path.iterdir()) == []
    finally:
        signal.sigwait({signal.SIGINT})                              # consume it
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        interrupt.restore(old)


def _claim_beside_others(args: tuple[str, object]) -> str:
    """In a forked process: claim one run directory once every process is ready; '' or why
    not."""
    path, barrier = args
    barrier.wait()  # type: ignore[attr-defined]
    try:
        with claim_output(path, kind=ADAPT_RUN, force=False):
            return ""
    except UsageError as err:
        return str(err)


def test_runs_started_together_in_one_new_directory_all_claim_their_outputs(tmp_path):
    """A batch's jobs start together, each writing a run in the same directory that does not
    exist yet: each makes the missing parents or uses those another made meanwhile (none is
    refused with 'File exists'); no lock is left behind."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    n = 12
    for round_ in range(5):
        parent = tmp_path / f"r{round_}" / "out" / "runs"
        with ctx.Manager() as manager:
            barrier = manager.Barrier(n)
            with ctx.Pool(n) as pool:
                errors = pool.map(_claim_beside_others,
                                  [(str(parent / f"t{i}"), barrier) for i in range(n)])
        assert errors == [""] * n
        assert not list((tmp_path / f"r{round_}").rglob(".*.lock"))
