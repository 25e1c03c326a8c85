"""The batch's jobs: one single command each, their graph, content keys and the done-record.

OUTDIR holds ``demos/<set>.parquet`` (ingest), ``index/<set>.index`` (index), ``runs/<track>/``
(adapt), ``report/`` (report), ``logs/<job>.log`` (each job's output and log, of the last batch run
that ran it) and ``batch.json``: every job's status, time and error line, and the content key of
each finished job. A job's key is a SHA-256 of its command, its arguments, the headadapt version
and the content of every file it reads (logs, index, head track, runs, files its options name); a
rerun skips a job whose key is recorded as done and whose outputs are still there, and redoes the
rest.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from headadapt_cli import __version__
from headadapt_cli.batch.manifest import Manifest, Options
from headadapt_cli.errors import UsageError

log = logging.getLogger(__name__)

RECORD_NAME = "batch.json"
RECORD_SCHEMA = "headadapt.batch/1"
LOCK_NAME = ".batch.lock"
#: report's figure processes inside a batch (the other jobs use the cores); ``[report] jobs``
REPORT_JOBS = 1
#: tries of a job whose worker died while running it (the first and one retry)
MAX_ATTEMPTS = 2

DONE, SKIPPED, FAILED, BLOCKED = "done", "skipped", "failed", "blocked"


@dataclass(frozen=True)
class JobSpec:
    """One job: ``headadapt COMMAND ARGV`` writing ``outputs``, reading ``inputs``."""

    id: str
    command: str
    argv: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    log_path: str
    key: str = ""
    attempt: int = 1
    verbosity: int = 0
    run: str = ""  # the batch run (its log holds this run's attempts of the job)


@dataclass(frozen=True)
class JobResult:
    """What a job ended with: ``exit_code`` 0 for done; ``error`` its one line otherwise."""

    id: str
    exit_code: int
    error: str | None
    time_s: float
    worker: str = ""
    cpu_s: float | None = None  # CPU time of the worker's process during the job
    attempt: int = 1  # attempts in this batch run, this one included (counted in its log)
    started: float | None = None  # UNIX time [s] the job started on its worker

    @property
    def ok(self) -> bool:
        return self.exit_code == 0


@dataclass(frozen=True)
class JobNode:
    """A job of the graph before it runs: ``deps`` must be done first. The report's runs are the
    adapt jobs that finished (``argv`` is completed then)."""

    id: str
    command: str
    inputs: tuple[str, ...]
    options: Options
    output: str
    deps: tuple[str, ...] = ()
    reads_deps: bool = False  # the report: each done dependency's output is an input


def _safe(job_id: str) -> str:
    return job_id.replace(":", "-").replace("/", "-")


@dataclass(frozen=True)
class Layout:
    """Where a batch in ``outdir`` writes each output."""

    outdir: Path

    def demoset(self, name: str) -> Path:
        return self.outdir / "demos" / f"{name}.parquet"

    def index(self, name: str) -> Path:
        return self.outdir / "index" / f"{name}.index"

    def run(self, name: str) -> Path:
        return self.outdir / "runs" / name

    def report(self) -> Path:
        return self.outdir / "report"

    def log(self, job_id: str) -> Path:
        return self.outdir / "logs" / f"{_safe(job_id)}.log"

    @property
    def record(self) -> Path:
        return self.outdir / RECORD_NAME


def plan(manifest: Manifest, layout: Layout) -> list[JobNode]:
    """The manifest's jobs in an order that respects their dependencies."""
    nodes: list[JobNode] = []
    for d in manifest.demos:
        demoset, index = str(layout.demoset(d.name)), str(layout.index(d.name))
        nodes.append(JobNode(f"ingest:{d.name}", "ingest", d.logs, d.ingest, demoset))
        nodes.append(JobNode(f"index:{d.name}", "index", (demoset,), d.index, index,
                             (f"ingest:{d.name}",)))
    for t in manifest.tracks:
        nodes.append(JobNode(f"adapt:{t.name}", "adapt", (str(layout.index(t.demos)),
                                                          t.head_track),
                             t.adapt, str(layout.run(t.name)), (f"index:{t.demos}",)))
    if manifest.report is not None and manifest.tracks:
        opts = manifest.report
        if "--jobs" not in opts.argv and "-j" not in opts.argv:
            opts = Options((*opts.argv, "--jobs", str(REPORT_JOBS)), opts.files)
        nodes.append(JobNode("report", "report", (), opts, str(layout.report()),
                             tuple(f"adapt:{t.name}" for t in manifest.tracks), reads_deps=True))
    return nodes


def spec_of(node: JobNode, layout: Layout, inputs: tuple[str, ...], digests: DigestCache,
            verbosity: int = 0, run: str = "") -> JobSpec:
    """The job ``node`` with its ``inputs`` (for the report: the runs done), and its key."""
    argv = (*inputs, "-o", node.output, "--force", *node.options.argv)
    files = (*inputs, *node.options.files)
    content = {"command": node.command, "version": __version__,
               "argv": list(argv), "files": {f: digests.digest(f) for f in files}}
    key = hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()
    return JobSpec(node.id, node.command, argv, files, (node.output,),
                   str(layout.log(node.id)), key, verbosity=verbosity, run=run)


# --- content digests -----------------------------------------------------------------------------


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class DigestCache:
    """SHA-256 of files and directories; a file's digest is reused while its size, mtime and
    inode are unchanged (kept in the record, so a rerun does not read every log again)."""

    known: dict[str, Any] = field(default_factory=dict)

    def _file(self, path: Path) -> str:
        st = path.stat()
        stamp = [st.st_size, st.st_mtime_ns, st.st_ino]
        old = self.known.get(str(path))
        if isinstance(old, dict) and old.get("stat") == stamp:
            return str(old["sha256"])
        digest = _file_digest(path)
        self.known[str(path)] = {"stat": stamp, "sha256": digest}
        return digest

    def digest(self, path: str) -> str | None:
        """The content's digest (a directory: of every file's relative path and digest);
        ``None`` if ``path`` does not exist."""
        p = Path(path)
        if p.is_dir():
            h = hashlib.sha256()
            for root, dirs, names in os.walk(p):
                dirs.sort()
                for name in sorted(names):
                    f = Path(root) / name
                    h.update(f"{f.relative_to(p).as_posix()}\0{self._file(f)}\n".encode())
            return h.hexdigest()
        if p.is_file():
            return self._file(p)
        return None


# --- the done-record -----------------------------------------------------------------------------


@dataclass
class Record:
    """``OUTDIR/batch.json``: each job's last status and, when done, its key."""

    path: Path
    manifest: str
    jobs: dict[str, dict[str, Any]] = field(default_factory=dict)
    digests: DigestCache = field(default_factory=DigestCache)

    @classmethod
    def load(cls, path: Path, manifest: str) -> Record:
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            return cls(path, manifest)
        except (OSError, ValueError):
            log.warning("%s: unreadable; every job is run again", path)
            return cls(path, manifest)
        if not isinstance(data, dict) or data.get("schema") != RECORD_SCHEMA:
            log.warning("%s: not a %s record; every job is run again", path, RECORD_SCHEMA)
            return cls(path, manifest)
        jobs = data.get("jobs") if isinstance(data.get("jobs"), dict) else {}
        digests = data.get("digests") if isinstance(data.get("digests"), dict) else {}
        return cls(path, manifest, dict(jobs or {}), DigestCache(dict(digests or {})))

    def is_done(self, spec: JobSpec) -> bool:
        old = self.jobs.get(spec.id, {})
        return (old.get("status") in (DONE, SKIPPED) and old.get("key") == spec.key
                and all(os.path.lexists(p) for p in spec.outputs))

    def set(self, job_id: str, **entry: Any) -> None:
        self.jobs[job_id] = entry

    def save(self) -> None:
        data = {"schema": RECORD_SCHEMA, "manifest": self.manifest, "version": __version__,
                "jobs": self.jobs, "digests": self.digests.known}
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp-part",
                                   dir=self.path.parent)
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(data, f, indent=1, sort_keys=True)
                f.write("\n")
            os.replace(tmp, self.path)
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)


def check_outdir(outdir: Path, inputs: Iterable[str]) -> None:
    """OUTDIR is new, empty or a batch's own (it holds ``batch.json``), and holds no input."""
    if os.path.islink(outdir):
        raise UsageError("the batch directory is a symbolic link; choose another", path=outdir)
    if outdir.exists():
        if not outdir.is_dir():
            raise UsageError("not a directory", path=outdir)
        if any(outdir.iterdir()) and not (outdir / RECORD_NAME).is_file():
            raise UsageError(f"exists and is not a batch directory (no {RECORD_NAME}); choose "
                             "another output", path=outdir)
    out = Path(os.path.abspath(outdir)).resolve()
    for inp in inputs:
        real = Path(inp).resolve()
        if real == out or out in real.parents or real in out.parents:
            raise UsageError(f"the batch directory and the input {inp} overlap; choose another "
                             "output", path=outdir)


@contextlib.contextmanager
def lock_outdir(outdir: Path) -> Any:
    """One batch at a time in ``outdir`` (``flock`` on ``OUTDIR/.batch.lock`` holding the PID)."""
    import fcntl

    outdir.mkdir(parents=True, exist_ok=True)
    lock = outdir / LOCK_NAME
    fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise UsageError(f"another headadapt batch runs in this directory (PID {owner}); "
                             "wait for it", path=outdir) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        try:
            yield
        finally:
            with contextlib.suppress(OSError):
                if os.path.samestat(os.fstat(fd), os.stat(lock)):
                    os.unlink(lock)
    finally:
        os.close(fd)


def remove_stale_temporaries(spec: JobSpec) -> None:
    """Temporaries a killed worker left beside the job's outputs (``.<name>.*.tmp-part``); the
    batch lock makes this run their only writer."""
    import shutil

    for out in spec.outputs:
        p = Path(out)
        if not p.parent.is_dir():
            continue
        for tmp in p.parent.glob(f".{p.name}.*.tmp-part"):
            if tmp.is_dir() and not tmp.is_symlink():
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
