"""The ``farmroute`` command line: parses, calls the application layer (farmroute.app), renders.

``main`` holds the Typer app, consoles and Ctrl-C handling; ``options`` the shared option types,
choices and the flags of the settings that library messages name; one module per group of
commands (``plan``: lines, plan, export, simulate, solvers; ``replan``: replan, compare;
``data``: generate, benchmark; ``train``: train, train-report); ``tables`` what they print.
"""

from farmroute.cli import data, plan, replan, train  # noqa: F401 - registers the commands
from farmroute.cli.main import INTERRUPTED, Interrupted, app, run

__all__ = ["INTERRUPTED", "Interrupted", "app", "run"]
