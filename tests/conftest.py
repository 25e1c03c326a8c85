import os
import sys
from pathlib import Path

from hypothesis import settings

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, str(Path(__file__).parent))

# CI machines are shared: judge properties, not wall-clock time per example. The examples are
# drawn the same way on every run and machine (a failure is reproducible anywhere, whatever CI's
# environment); HEADADAPT_NEW_EXAMPLES=1 draws new ones, to search wider.
settings.register_profile("headadapt", deadline=None,
                          derandomize=not os.environ.get("HEADADAPT_NEW_EXAMPLES"))
settings.load_profile("headadapt")

from browser import chromium  # noqa: E402, F401 (the page tests' fixture)
