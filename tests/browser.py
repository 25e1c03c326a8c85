"""Headless Chromium for the report's page tests: Debian's package, installed when missing."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")


@pytest.fixture(scope="module")
def chromium() -> Path:
    """Debian's chromium; installed here when missing (root in this environment and in CI)."""
    if not CHROMIUM.exists():
        subprocess.run(["apt-get", "update"], check=True, capture_output=True)
        subprocess.run(["apt-get", "install", "-y", "chromium"], check=True, capture_output=True,
                       env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
    assert CHROMIUM.exists()
    return CHROMIUM


def run_chromium(binary: Path, tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    """``chromium --headless ARGS`` with a throw-away profile in ``tmp_path``, no network."""
    cmd = [str(binary), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)
