"""``python -m tremorlab.cli``."""

import sys

from tremorlab.cli import run

sys.exit(run())
