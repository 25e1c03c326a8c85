import os
import sys
from pathlib import Path

from hypothesis import settings

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, str(Path(__file__).parent))

# CI machines are shared: judge properties, not wall-clock time per example. In CI the examples
# are drawn the same way every run (a failure there is reproducible); locally they vary.
settings.register_profile("headadapt", deadline=None, derandomize=bool(os.environ.get("CI")))
settings.load_profile("headadapt")

from browser import chromium  # noqa: E402, F401 (the page tests' fixture)
