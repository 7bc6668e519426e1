"""``python -m farmroute.cli``."""

from farmroute.cli import run

run()
