"""The batch manifest (TOML): read, checked against the commands' own options, before any job.

Layout (paths relative to the manifest's directory; option keys are the commands' long options
without ``--``, ``-`` or ``_`` alike)::

    [ingest]                      # options of every ingest (likewise [index], [adapt])
    head-topic = "/head_tracker/pose"

    [demos.book]                  # a demonstration set: its logs -> ingest -> index
    logs = ["demos/book-*.bag"]   # files, directories or glob patterns
    ingest = { task = "book" }    # this set's own options (win over [ingest])
    index = { beta = 0.1 }

    [[tracks]]                    # a head track adapted against the index of a set
    name = "book-static"
    demos = "book"
    head_track = "tracks/book-track-static.bag"
    adapt = { truth = "tracks/book-track-static.bag" }

    [report]                      # optional: a report over every run
    fail-on = ["ik_failures>0"]

Every refusal is one line naming the manifest, the line and the key.
"""

from __future__ import annotations

import glob
import importlib
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click

from headadapt_cli.errors import InputError, UsageError

#: the commands a batch runs, in the order of its graph
COMMANDS = ("ingest", "index", "adapt", "report")
#: long options the batch sets itself (outputs, replacing its own outputs, the result format)
RESERVED = frozenset({"output", "force", "json"})
TOP_KEYS = frozenset({"demos", "tracks", *COMMANDS})
DEMOS_KEYS = frozenset({"logs", "ingest", "index"})
TRACK_KEYS = frozenset({"name", "demos", "head_track", "adapt"})
#: a demonstration set's or a track's name: also a file or directory name in OUTDIR
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\Z")


@dataclass(frozen=True)
class Options:
    """One command's options as command-line arguments, and the files they name (inputs)."""

    argv: tuple[str, ...] = ()
    files: tuple[str, ...] = ()


@dataclass(frozen=True)
class DemoSet:
    """``[demos.NAME]``: logs ingested into one demonstration set, indexed for ``adapt``."""

    name: str
    logs: tuple[str, ...]
    ingest: Options
    index: Options


@dataclass(frozen=True)
class Track:
    """One ``[[tracks]]`` entry: a head track adapted against the index of ``demos``."""

    name: str
    demos: str
    head_track: str
    adapt: Options


@dataclass(frozen=True)
class Manifest:
    path: str
    demos: tuple[DemoSet, ...]
    tracks: tuple[Track, ...]
    report: Options | None


def command(name: str) -> click.Command:
    """The click command ``headadapt NAME`` (the one the batch runs, and checks options with)."""
    from headadapt_cli.cli import COMMANDS as MODULES

    return importlib.import_module(f"headadapt_cli.commands.{MODULES[name]}").command


# --- where a key is in the text (tomllib gives no line numbers) ----------------------------------

_HEADER = re.compile(r"\s*\[(\[)?\s*([^\]\[]+?)\s*\]\]?\s*(#.*)?$")


class _Lines:
    """Line numbers of the manifest's tables and keys, found in its text."""

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()
        #: (dotted table name, occurrence of that name, first line index, end line index)
        self.sections: list[tuple[str, int, int, int]] = []
        seen: dict[str, int] = {}
        start, name = 0, ""
        for i, line in enumerate(self.lines):
            m = _HEADER.match(line)
            if m:
                self._close(name, seen, start, i)
                name, start = ".".join(p.strip().strip("\"'") for p in m.group(2).split(".")), i
        self._close(name, seen, start, len(self.lines))

    def _close(self, name: str, seen: dict[str, int], start: int, end: int) -> None:
        n = seen.get(name, 0)
        seen[name] = n + 1
        self.sections.append((name, n, start, end))

    def _section(self, name: str, occurrence: int) -> tuple[int, int] | None:
        for s_name, n, start, end in self.sections:
            if s_name == name and n == occurrence:
                return start, end
        return None

    def _key_in(self, span: tuple[int, int], key: str, first: int | None = None) -> int | None:
        pattern = re.compile(rf"(^|[\s{{,.]){_key_regex(key)}\s*=")
        for i in range(first if first is not None else span[0], span[1]):
            if pattern.search(self.lines[i].split("#", 1)[0]):
                return i
        return None

    def line(self, table: str, key: str | None = None, *, occurrence: int = 0,
             sub: str | None = None) -> int:
        """1-based line of ``key`` in ``table`` (``sub``: in its subtable ``sub``)."""
        if sub is not None:
            own = self._own_subtable(table, occurrence, sub)
            if own is not None:
                at = self._key_in(own, key) if key else own[0]
                return (at if at is not None else own[0]) + 1
        span = self._section(table, occurrence)
        if span is None:
            return 1
        at = None
        if sub is not None:
            parent = self._key_in(span, sub)
            if parent is not None:
                at = self._key_in(span, key, parent) if key else parent
                at = parent if at is None else at
        elif key is not None:
            at = self._key_in(span, key)
        return (at if at is not None else span[0]) + 1

    def _own_subtable(self, table: str, occurrence: int, sub: str) -> tuple[int, int] | None:
        """``[table.sub]`` written as a header of its own (after the ``occurrence``-th
        ``[[table]]`` for an array of tables)."""
        span = self._section(table, occurrence)
        for s_name, _, start, end in self.sections:
            if s_name == f"{table}.{sub}" and (span is None or start >= span[0]):
                nxt = self._section(table, occurrence + 1)
                if nxt is None or start < nxt[0]:
                    return start, end
        return None


def _key_regex(key: str) -> str:
    variants = {key, key.replace("_", "-"), key.replace("-", "_")}
    alts = "|".join(re.escape(v) for v in sorted(variants))
    return rf"[\"']?(?:{alts})[\"']?"


def _norm(key: str) -> str:
    return key.replace("_", "-")


# --- reading -------------------------------------------------------------------------------------


class _Reader:
    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.base = path.parent
        self.where = _Lines(text)

    def fail(self, line: int, key: str, problem: str, error: type = UsageError) -> None:
        raise error(f"line {line}, {key}: {problem}", path=self.path)

    def table(self, value: object, line: int, key: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            self.fail(line, key, f"must be a table, not {type(value).__name__}")
        assert isinstance(value, dict)
        return value

    def known(self, table: dict, allowed: frozenset[str], label: str, line_of: Any) -> None:
        for key in table:
            if key.replace("-", "_") not in allowed:
                self.fail(line_of(key), f"{label}.{key}" if label else key,
                          f"unknown key; expected one of {', '.join(sorted(allowed))}")

    def file(self, value: object, line: int, key: str) -> str:
        if not isinstance(value, str) or not value:
            self.fail(line, key, "must be a path (a string)")
        assert isinstance(value, str)
        path = Path(os.path.expanduser(value))
        path = path if path.is_absolute() else self.base / path
        if not os.path.exists(path):
            self.fail(line, key, f"no such file: {path}", InputError)
        return os.path.abspath(path)

    def files(self, value: object, line: int, key: str) -> tuple[str, ...]:
        items = value if isinstance(value, list) else [value]
        out: list[str] = []
        for item in items:
            if isinstance(item, str) and glob.has_magic(item):
                pattern = item if os.path.isabs(item) else str(self.base / item)
                found = sorted(glob.glob(os.path.expanduser(pattern)))
                if not found:
                    self.fail(line, key, f"no file matches {item!r}", InputError)
                out += [os.path.abspath(p) for p in found]
            else:
                out.append(self.file(item, line, key))
        if not out:
            self.fail(line, key, "names no file")
        return tuple(out)

    def options(self, name: str, layers: list[tuple[dict, Any, str]]) -> Options:
        """The options of command ``name`` from ``layers`` (later ones win): (table, line of a
        key, label of the table)."""
        cmd = command(name)
        by_key: dict[str, click.Option] = {}
        for p in cmd.params:
            if isinstance(p, click.Option):
                for opt in (*p.opts, *p.secondary_opts):
                    if opt.startswith("--") and opt[2:] not in RESERVED:
                        by_key[opt[2:]] = p
        chosen: dict[str, tuple[click.Option, str, object, int, str]] = {}
        for table, line_of, label in layers:
            for key, value in table.items():
                found = by_key.get(_norm(key))
                if found is None:
                    self.fail(line_of(key), f"{label}.{key}", f"not an option of `headadapt "
                              f"{name}`; options: {', '.join(sorted(by_key))}")
                assert found is not None
                chosen[str(found.name)] = (found, _norm(key), value, line_of(key),
                                           f"{label}.{key}")
        argv: list[str] = []
        files: list[str] = []
        for option, key, value, line, label in chosen.values():
            args, named = self._option(option, key, value, line, label)
            argv += args
            files += named
        return Options(tuple(argv), tuple(files))

    def _option(self, p: click.Option, key: str, value: object, line: int,
                label: str) -> tuple[list[str], list[str]]:
        flag = f"--{key}"
        if p.is_flag:
            if not isinstance(value, bool):
                self.fail(line, label, f"must be true or false, not {value!r}")
            if flag in p.secondary_opts:  # --no-x = true means the secondary
                return ([flag] if value else []), []
            if value:
                return [flag], []
            return ([p.secondary_opts[0]] if p.secondary_opts else []), []
        values = value if (p.multiple or p.nargs > 1) and isinstance(value, list) else [value]
        if p.nargs > 1 and not p.multiple:
            values = [value]
        args: list[str] = []
        files: list[str] = []
        for v in values:
            items = v if p.nargs > 1 else [v]
            if not isinstance(items, list) or (p.nargs > 1 and len(items) != p.nargs):
                self.fail(line, label, f"must be a list of {p.nargs} values, not {v!r}")
            assert isinstance(items, list)
            strs = []
            for item in items:
                if isinstance(item, dict | list):
                    self.fail(line, label, f"must be a single value, not {item!r}")
                if isinstance(p.type, click.Path):
                    item = self.file(item, line, label)
                    files.append(item)
                strs.append(repr(item) if isinstance(item, float) else str(item))
            args += [flag, *strs]
        return args, files


def read_manifest(path: str | os.PathLike[str]) -> Manifest:
    """Read and check the manifest ``path``; :class:`UsageError` or :class:`InputError` (a
    missing file) naming the line and key, before anything is run."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError("no such manifest", path=path) from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read the manifest ({err})", path=path) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        m = re.search(r"\(at line (\d+), column \d+\)", str(err))
        where = f"line {m.group(1)}: " if m else ""
        problem = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(err))
        raise UsageError(f"{where}not valid TOML: {problem}", path=path) from None
    r = _Reader(path, text)
    w = r.where
    r.known(data, TOP_KEYS, "", lambda k: w.line("", k))
    defaults: dict[str, tuple[dict[str, Any], Any, str]] = {}
    for name in COMMANDS:
        if name in data:
            defaults[name] = (r.table(data[name], w.line(name), name),
                              lambda k, n=name: w.line(n, k), name)
            r.options(name, [defaults[name]])  # checked even if no entry uses it

    def layers(name: str, own: object, table: str, occurrence: int, label: str) -> list:
        out: list[tuple[dict[str, Any], Any, str]] = [defaults[name]] if name in defaults else []
        if own is not None:
            own_t = r.table(own, w.line(table, name, occurrence=occurrence), f"{label}.{name}")
            out.append((own_t, lambda k: w.line(table, k, occurrence=occurrence, sub=name),
                        f"{label}.{name}"))
        return out

    demos_t = r.table(data.get("demos", {}), w.line("", "demos"), "demos")
    if not demos_t:
        raise UsageError("line 1, demos: no demonstration set ([demos.NAME] with logs = [...])",
                         path=path)
    demos = []
    for name, entry in demos_t.items():
        table = f"demos.{name}"
        label = f"demos.{name}"
        entry = r.table(entry, w.line(table), label)
        if not NAME_RE.match(name):
            r.fail(w.line(table), label, "a name of letters, digits, '.', '_' or '-'")
        r.known(entry, DEMOS_KEYS, label, lambda k, t=table: w.line(t, k))
        if "logs" not in entry:
            r.fail(w.line(table), label, "no logs = [...]")
        logs = r.files(entry["logs"], w.line(table, "logs"), f"{label}.logs")
        demos.append(DemoSet(name, logs,
                             r.options("ingest", layers("ingest", entry.get("ingest"), table, 0,
                                                        label)),
                             r.options("index", layers("index", entry.get("index"), table, 0,
                                                       label))))
    tracks_v = data.get("tracks", [])
    if not isinstance(tracks_v, list):
        r.fail(w.line("", "tracks"), "tracks", "must be an array of tables ([[tracks]])")
    tracks: list[Track] = []
    seen: dict[str, int] = {}
    for i, entry in enumerate(tracks_v):
        label = f"tracks[{i + 1}]"
        entry = r.table(entry, w.line("tracks", occurrence=i), label)
        def line_of(k: str | None, i: int = i) -> int:
            return w.line("tracks", k, occurrence=i)

        entry = {k.replace("-", "_") if k.replace("-", "_") in TRACK_KEYS else k: v
                 for k, v in entry.items()}
        r.known(entry, TRACK_KEYS, label, line_of)
        for key in ("name", "demos", "head_track"):
            if key not in entry:
                r.fail(w.line("tracks", occurrence=i), label, f"no {key} = ...")
        name = entry["name"]
        if not isinstance(name, str) or not NAME_RE.match(name):
            r.fail(line_of("name"), f"{label}.name",
                   "a name of letters, digits, '.', '_' or '-'")
        if name in seen:
            r.fail(line_of("name"), f"{label}.name",
                   f"duplicate track name {name!r} (also at line {seen[name]})")
        seen[name] = line_of("name")
        if entry["demos"] not in demos_t:
            r.fail(line_of("demos"), f"{label}.demos", f"no demonstration set "
                   f"{entry['demos']!r}; known: {', '.join(demos_t)}")
        head = r.file(entry["head_track"], line_of("head_track"), f"{label}.head_track")
        tracks.append(Track(name, entry["demos"], head,
                            r.options("adapt", layers("adapt", entry.get("adapt"), "tracks", i,
                                                      label))))
    report = None
    if "report" in data:
        report = r.options("report", [defaults["report"]])
    manifest = Manifest(str(path), tuple(demos), tuple(tracks), report)
    _check_with_click(manifest, r)
    return manifest


def _check_with_click(manifest: Manifest, r: _Reader) -> None:
    """Every job's arguments parsed by its command (types, choices), nothing run."""
    w = r.where

    def check(name: str, args: list[str], opts: Options, line_of: Any, label: str) -> None:
        cmd = command(name)
        try:
            cmd.make_context(name, [*args, *opts.argv], obj={"quiet": True})
        except click.ClickException as err:
            param = getattr(err, "param", None)
            key = param.opts[-1].lstrip("-") if param is not None and param.opts else None
            line = line_of(key) if key else line_of(None)
            r.fail(line, f"{label}.{key}" if key else label, err.format_message())

    for d in manifest.demos:
        table = f"demos.{d.name}"
        check("ingest", [*d.logs, "-o", "x.parquet"], d.ingest,
              lambda k, t=table: w.line(t, k, sub="ingest") if k else w.line(t),
              f"demos.{d.name}.ingest")
        check("index", ["x.parquet", "-o", "x.index"], d.index,
              lambda k, t=table: w.line(t, k, sub="index") if k else w.line(t),
              f"demos.{d.name}.index")
    for i, t in enumerate(manifest.tracks):
        check("adapt", ["x.index", t.head_track, "-o", "x"], t.adapt,
              lambda k, i=i: (w.line("tracks", k, occurrence=i, sub="adapt") if k
                              else w.line("tracks", occurrence=i)), f"tracks[{i + 1}].adapt")
    if manifest.report is not None:
        check("report", ["x", "-o", "y"], manifest.report,
              lambda k: w.line("report", k), "report")
