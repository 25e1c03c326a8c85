"""Reading the small TOML files a user passes (ingest config, person, robot): one place for the
read, the parse and the refusal of top-level names the file may not hold."""

from __future__ import annotations

import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from headadapt_cli.errors import HeadadaptError


def read_toml(path: Path, what: str, known: Iterable[str], *, error: type[HeadadaptError],
              names: str = "table") -> dict[str, Any]:
    """The TOML file ``path`` (a ``what``, e.g. "person file") as a dict whose top-level
    ``names`` (tables or keys) are all ``known``; anything else is ``error`` naming the file."""
    try:
        data = tomllib.loads(path.read_text())
    except OSError as err:
        raise error(f"cannot read {what}: {err.strerror or err}", path=path) from err
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise error(f"not a TOML {what} ({err})", path=path) from err
    known = sorted(known)
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise error(f"unknown {what} {names}(s) {', '.join(unknown)}; expected "
                    f"{', '.join(f'[{k}]' if names == 'table' else k for k in known)}",
                    path=path)
    return data
