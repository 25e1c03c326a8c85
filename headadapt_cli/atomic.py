"""Outputs that appear complete or not at all, replace only headadapt's own files, one writer each.

A command claims its output before any work (:func:`claim_output`):

- the path's shape is checked: not the current directory or one of its parents, not a symbolic
  link (dangling or not), its directory writable (or creatable);
- an output that is, contains or lies inside one of the command's inputs is refused (symbolic
  links resolved), with ``--force`` too;
- an existing output is refused unless ``force``; with ``force`` it is replaced only if headadapt
  wrote it: a directory output carries a ``.headadapt`` stamp (JSON: schema, command, the entries
  written) and is replaced only when it holds nothing but the entries its stamp lists, written by
  the same command; a file output only when it is recognisably of its kind (:data:`DEMOSET`,
  :data:`INDEX`, ... each with a check on the file itself, no sidecar);
- an exclusive lock (``fcntl.flock`` on ``.<name>.lock`` beside the output, holding the PID) is
  held until the output is written or the run fails; a second run fails at once naming the PID.

The writers (:func:`atomic_file`, :func:`atomic_dir`) take over the claim for their path (or make
one of their own), write under a temporary name beside the output and rename it into place: onto
a path that did not exist with ``renameat2(RENAME_NOREPLACE)`` (a path that appeared meanwhile is
never replaced), onto the verified old output by an atomic exchange. The temporary output, the
lock and any directory the claim created are removed however the run ends, on SIGINT and SIGTERM
too (``cli.main`` turns them into :class:`~headadapt_cli.errors.Interrupted`; the steps that must
not be cut in half wait for them: :func:`~headadapt_cli.interrupt.held`).

A claim not taken over by a writer (the run failed first) is released when the function that made
it returns (:func:`holds_outputs`), by the command line's error boundary, by the next claim of the
same path in the process, or at exit.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import errno
import functools
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import ParamSpec, TypeVar

from headadapt_cli import interrupt
from headadapt_cli.errors import UsageError
from headadapt_cli.interrupt import held

P = ParamSpec("P")
T = TypeVar("T")

#: the stamp file of a directory output
STAMP_NAME = ".headadapt"
STAMP_SCHEMA = "headadapt.output/1"
#: entries named in a refusal before "and N more"
_SHOWN = 5


# --- kinds of output -----------------------------------------------------------------------------


@dataclass(frozen=True)
class OutputKind:
    """What a command writes. A directory kind names its ``command`` (written into the stamp); a
    file kind has ``recognise(path)``: ``None`` if the file is one headadapt wrote, else why not."""

    label: str  # with its article: "an index"
    command: str | None = None
    recognise: Callable[[Path], str | None] | None = None

    @property
    def is_dir(self) -> bool:
        return self.command is not None


def schema_prefix(schema: str) -> str:
    """``'headadapt.index/1'`` -> ``'headadapt.index/'``: a file of any version of a schema is
    one headadapt wrote (an older version may be replaced)."""
    return schema.split("/")[0] + "/"


def npz_meta(path: Path) -> dict | None:
    """The JSON ``meta`` entry of an ``.npz`` file (index, head-pose model), or None."""
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as z:
            raw = z["meta"]
        text = bytes(raw).decode() if raw.dtype == np.uint8 else str(raw)
        meta = json.loads(text)
    except Exception:  # zipfile, zlib, KeyError, ValueError: not ours
        return None
    return meta if isinstance(meta, dict) else None


def _never(path: Path) -> str | None:
    return "a joint CSV may be a recording of the robot's and is never replaced"


# The file kinds (demonstration set, index, head track, head-pose model) are defined by the
# modules that own their formats, with the check that recognises them (``model.DEMOSET``,
# ``index.INDEX``, ``headtrack.HEAD_TRACK``, ``headpose.modelio.HEADPOSE_MODEL``).
JOINT_CSV = OutputKind("a joint CSV", recognise=_never)
ADAPT_RUN = OutputKind("a run directory", command="adapt")
REPORT = OutputKind("a report directory", command="report")
SIMULATION = OutputKind("a simulation directory", command="simulate")
#: what a library caller gets when it names no kind: a plain file, never replaced if it exists
PLAIN_FILE = OutputKind("a file", recognise=lambda p: "not a file of a known headadapt kind")


# --- the path's shape, inputs, ownership ---------------------------------------------------------


def _real(path: Path) -> Path:
    """``path`` with its directory's symbolic links resolved (not the last component's)."""
    return Path(os.path.realpath(path.parent)) / path.name


#: tries to check, make and lock an output's parents, while other claims remove the parents
#: they made (empty: released without writing) meanwhile
_MAKE_ATTEMPTS = 50


def _shown(names: list[str], total: int) -> str:
    more = f" and {total - len(names)} more" if total > len(names) else ""
    return ", ".join(names) + more


def _check_shape(path: Path) -> None:
    absolute = Path(os.path.abspath(path))
    real = _real(absolute) if absolute.name else absolute
    cwd = Path(os.path.realpath(os.getcwd()))
    if not absolute.name or real == cwd or real in cwd.parents:
        raise UsageError("the output must not be the current directory or one of its parents; "
                         "name a new file or directory", path=path)
    if os.path.islink(absolute):
        target = os.readlink(absolute)
        what = "a dangling symbolic link" if not os.path.exists(absolute) else "a symbolic link"
        raise UsageError(f"the output is {what} (to {target}); give the path it points to, or "
                         "remove the link", path=path)
    for _ in range(_MAKE_ATTEMPTS):  # the nearest existing parent, unless removed meanwhile
        ancestor = absolute.parent
        while not os.path.lexists(ancestor):
            ancestor = ancestor.parent
        if not ancestor.is_dir():
            if not os.path.lexists(ancestor):
                continue
            raise UsageError(f"cannot create the output: {ancestor} is not a directory",
                             path=path)
        if os.access(ancestor, os.W_OK | os.X_OK):
            return
        if os.path.lexists(ancestor):
            break
    raise UsageError(f"cannot write in {ancestor} (permission denied or read-only)", path=path)


def _check_inputs(path: Path, inputs: Iterable[str | os.PathLike[str] | None]) -> None:
    out = _real(Path(os.path.abspath(path)))
    for inp in inputs:
        if inp is None:
            continue
        real = Path(inp).resolve()
        if real == out:
            what = "is"
        elif out in real.parents:
            what = "contains"
        elif real in out.parents:
            what = "lies inside"
        else:
            continue
        raise UsageError(f"the output {what} the input {inp}; choose another output path",
                         path=path)


def _entries(root: Path) -> Iterator[str]:
    """Every file and directory under ``root`` (relative, POSIX), symbolic links not followed."""
    for dirpath, dirnames, filenames in os.walk(root):
        rel = Path(dirpath).relative_to(root)
        for name in (*dirnames, *filenames):
            yield (rel / name).as_posix()


def read_stamp(path: Path) -> dict | None:
    """The ``.headadapt`` stamp of directory ``path``, or ``None`` if it has none (or a bad one)."""
    try:
        stamp = json.loads((path / STAMP_NAME).read_text())
    except (OSError, ValueError):
        return None
    ok = (isinstance(stamp, dict) and stamp.get("schema") == STAMP_SCHEMA
          and isinstance(stamp.get("files"), list))
    return stamp if ok else None


def _foreign(path: Path, kind: OutputKind) -> str | None:
    """``None`` if ``force`` may replace the existing ``path``, else why not."""
    if kind.is_dir:
        if not path.is_dir():
            return f"it is a file, not {kind.label} written by `headadapt {kind.command}`"
        stamp = read_stamp(path)
        if stamp is not None and stamp.get("command") != kind.command:
            return (f"it is a directory written by `headadapt {stamp.get('command')}`, not by "
                    f"`headadapt {kind.command}`")
        listed = set(stamp["files"]) if stamp else set()
        shown: list[str] = []
        total = 0
        for entry in _entries(path):
            if entry == STAMP_NAME or entry in listed:
                continue
            total += 1
            if len(shown) < _SHOWN:
                shown.append(entry)
        if total:
            return f"it holds entries headadapt did not write: {_shown(shown, total)}"
        return None
    if not path.is_file():
        return f"it is not a file, not {kind.label}"
    assert kind.recognise is not None
    why = kind.recognise(path)
    return None if why is None else f"it is not {kind.label} headadapt wrote ({why})"


# --- renames that never replace what they should not ---------------------------------------------

_AT_FDCWD = -100
_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2
_renameat2: Callable[..., int] | None
try:
    _renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
except (AttributeError, OSError):  # not glibc ≥ 2.28: fall back to link / check-then-rename
    _renameat2 = None


def _rename2(src: Path, dst: Path, flags: int) -> None:
    if _renameat2 is None:
        raise OSError(errno.ENOSYS, "renameat2 unavailable")
    if _renameat2(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err), str(dst))


def rename_noreplace(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst``; :class:`FileExistsError` if ``dst`` exists (even empty)."""
    try:
        _rename2(src, dst, _RENAME_NOREPLACE)
        return
    except OSError as err:
        if err.errno not in (errno.ENOSYS, errno.EINVAL):
            raise
    if src.is_dir():
        if os.path.lexists(dst):
            raise FileExistsError(errno.EEXIST, "exists", str(dst))
        os.rename(src, dst)
    else:
        os.link(src, dst)  # fails if dst exists
        os.unlink(src)


def _exchange(a: Path, b: Path) -> None:
    """Swap ``a`` and ``b`` atomically (two renames where the file system cannot)."""
    try:
        _rename2(a, b, _RENAME_EXCHANGE)
        return
    except OSError as err:
        if err.errno not in (errno.ENOSYS, errno.EINVAL):
            raise
    aside = b.with_name(f".{b.name}.old-{os.getpid()}")
    rename_noreplace(b, aside)
    try:
        rename_noreplace(a, b)
    except BaseException:
        rename_noreplace(aside, b)
        raise
    os.rename(aside, a)


def _remove(path: Path) -> None:
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path, ignore_errors=True)
    elif os.path.lexists(path):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)


# --- the claim -----------------------------------------------------------------------------------

_CLAIMS: dict[str, Claim] = {}


def _key(path: Path) -> str:
    return str(_real(Path(os.path.abspath(path))))


def _lock_owner(lock: Path) -> str:
    for _ in range(20):  # the other run may not have written its PID yet
        with contextlib.suppress(OSError):
            pid = lock.read_text().strip()
            if pid:
                return pid
        time.sleep(0.01)
    return "unknown"


class Claim:
    """The right to write one output: checked, locked; see the module docstring."""

    def __init__(self, path: Path, kind: OutputKind, force: bool) -> None:
        self.path, self.kind, self.force = path, kind, force
        self.lock = path.with_name(f".{path.name}.lock")
        self.existed = False
        self._pid = os.getpid()  # a forked worker must not release its parent's lock
        self._fd: int | None = None
        self._made: list[Path] = []

    def acquire(self) -> None:
        parent = self.path.parent
        try:
            for attempt in range(_MAKE_ATTEMPTS):
                try:
                    self._make_parents()
                    with held():  # a signal between creating the lock and holding it: a stray
                        self._lock()
                    break
                except FileNotFoundError:  # another claim removed a parent it had made, empty
                    if attempt == _MAKE_ATTEMPTS - 1:
                        raise
        except OSError as err:
            self.release()
            raise UsageError(f"cannot write in {parent} ({err.strerror or err})",
                             path=self.path) from None
        except BaseException:  # a signal delivered as the lock is taken, a refusal
            self.release()
            raise
        try:
            self.check()
        except BaseException:
            self.release()
            raise

    def _make_parents(self) -> None:
        """Make the output's missing parent directories; one another process (a batch's other
        job) made meanwhile is used as it is, and not this claim's to remove."""
        missing = []
        p = self.path.parent
        while not os.path.lexists(p):
            missing.append(p)
            p = p.parent
        for d in reversed(missing):
            try:
                d.mkdir()
            except FileExistsError:
                if not d.is_dir():
                    raise
                continue
            self._made.append(d)

    def _lock(self) -> None:
        import fcntl

        while True:
            fd = os.open(self.lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise UsageError(f"the output is being written by another headadapt run (PID "
                                 f"{_lock_owner(self.lock)}); wait for it or choose another "
                                 "output", path=self.path) from None
            try:  # the lock file we locked may have been removed by a run that just finished
                same = os.path.samestat(os.fstat(fd), os.stat(self.lock))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    def check(self) -> None:
        """Refuse an existing output unless ``force`` and headadapt's own (see the module)."""
        self.existed = os.path.lexists(self.path)
        if not self.existed:
            return
        if not self.force:
            raise UsageError("output exists (use --force to replace it)", path=self.path)
        why = _foreign(self.path, self.kind)
        if why is not None:
            raise UsageError(f"--force replaces only an output headadapt wrote, and {why}; "
                             "nothing was changed", path=self.path)

    def commit(self, tmp: Path) -> None:
        """Put ``tmp`` at the output path: onto nothing, or onto the verified old output (never
        after a signal: see :func:`~headadapt_cli.interrupt.check`)."""
        with held():
            interrupt.check()
            if not os.path.lexists(self.path):
                try:
                    rename_noreplace(tmp, self.path)
                except FileExistsError:
                    raise UsageError("the output appeared while this run was writing it; it was "
                                     "left as it is and nothing was written",
                                     path=self.path) from None
            else:
                if not self.existed:
                    raise UsageError("the output appeared while this run was writing it; it "
                                     "was left as it is and nothing was written", path=self.path)
                self.check()  # still headadapt's own?
                if tmp.is_dir():
                    _exchange(tmp, self.path)  # tmp now holds the old output
                    _remove(tmp)
                else:
                    os.replace(tmp, self.path)
            self._made.clear()  # the directories now hold the output

    def release(self) -> None:
        """Remove the lock (and any directory made for the output that stayed empty)."""
        if os.getpid() != self._pid:
            return
        _CLAIMS.pop(_key(self.path), None)
        if self._fd is not None:
            with contextlib.suppress(OSError):
                if os.path.samestat(os.fstat(self._fd), os.stat(self.lock)):
                    os.unlink(self.lock)
            os.close(self._fd)
            self._fd = None
        for d in reversed(self._made):
            with contextlib.suppress(OSError):
                d.rmdir()
        self._made.clear()

    def __enter__(self) -> Claim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def claim_output(path: str | os.PathLike[str], *, kind: OutputKind, force: bool,
                 inputs: Iterable[str | os.PathLike[str] | None] = ()) -> Claim:
    """Check and lock the output ``path`` of a command before any work (see the module).

    Raises :class:`UsageError` (exit 2) with one line if the output may not be written. The claim
    is held until the writer of ``path`` finishes; ``with claim_output(...)`` releases it at the
    end of the block.
    """
    path = Path(path)
    _check_shape(path)
    _check_inputs(path, inputs)
    old = _CLAIMS.pop(_key(path), None)
    if old is not None:  # an earlier call in this process that failed before writing
        old.release()
    claim = Claim(path, kind, force)
    _CLAIMS[_key(path)] = claim  # before the lock exists: a signal then still releases it
    claim.acquire()
    return claim


def release_claims() -> None:
    """Release every claim of this process (the error boundary and exit call this)."""
    for claim in list(_CLAIMS.values()):
        claim.release()


atexit.register(release_claims)


def holds_outputs(fn: Callable[P, T]) -> Callable[P, T]:
    """Decorate a function that claims outputs: the claims it made and did not use up (it failed
    first, or wrote nothing there) are released when it returns or raises."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> T:
        before = set(_CLAIMS)
        try:
            return fn(*args, **kwargs)
        finally:
            for key in set(_CLAIMS) - before:
                claim = _CLAIMS.get(key)
                if claim is not None:
                    claim.release()

    return wrapper


@contextlib.contextmanager
def _held(path: Path, kind: OutputKind, force: bool) -> Iterator[Claim]:
    """The claim on ``path`` made earlier in this process, or a new one; released at the end."""
    claim = _CLAIMS.get(_key(path))
    if claim is None:
        claim = claim_output(path, kind=kind, force=force)
    try:
        yield claim
    finally:
        claim.release()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike[str], force: bool = True, *,
                kind: OutputKind = PLAIN_FILE) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; it becomes ``path`` when the block succeeds.

    Uses the claim on ``path`` if one is held (its ``force``), else claims it with ``force``.
    """
    path = Path(path)
    with _held(path, kind, force) as claim:
        tmp_path: Path | None = None
        try:
            with held():  # a signal now would leave the temporary behind
                fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp-part",
                                           dir=path.parent)
                os.close(fd)
                tmp_path = Path(tmp)
            os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
            yield tmp_path
            claim.commit(tmp_path)
        finally:
            if tmp_path is not None:
                _remove(tmp_path)


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike[str], force: bool = False, *,
               kind: OutputKind) -> Iterator[Path]:
    """Yield a temporary directory beside ``path``; it becomes ``path`` when the block succeeds,
    stamped with ``.headadapt`` (``kind.command`` and every entry written).

    Uses the claim on ``path`` if one is held (its ``force``), else claims it with ``force``.
    """
    path = Path(path)
    with _held(path, kind, force) as claim:
        tmp: Path | None = None
        try:
            with held():  # a signal now would leave the temporary behind
                tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp-part",
                                            dir=path.parent))
            os.chmod(tmp, 0o777 & ~_umask())
            yield tmp
            stamp = {"schema": STAMP_SCHEMA, "command": kind.command,
                     "files": sorted(_entries(tmp))}
            (tmp / STAMP_NAME).write_text(json.dumps(stamp, indent=1) + "\n")
            claim.commit(tmp)
        finally:
            if tmp is not None:
                _remove(tmp)
