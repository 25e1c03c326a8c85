"""headadapt: adapt demonstrated Baxter trajectories to a new head track.

The library lives in this package; ``headadapt_cli.cli`` is a thin click layer over it.
"""

import logging

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())
