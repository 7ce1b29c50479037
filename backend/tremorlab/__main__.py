"""``python -m tremorlab``: the command line."""

import sys

from tremorlab.cli import run

sys.exit(run())
