import os
import sys
from pathlib import Path

from hypothesis import settings

os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, str(Path(__file__).parent))

# CI machines are shared: judge properties, not wall-clock time per example
settings.register_profile("headadapt", deadline=None)
settings.load_profile("headadapt")
