"""The Typer app, its consoles and logging, Ctrl-C handling and the global options.

Data go to stdout, progress and messages to stderr. Exit codes: 0 ok, 1 failure, 2 bad input,
130 interrupted (Ctrl-C: one line on stderr saying what was kept, no traceback).
"""

from __future__ import annotations

import logging
import sys
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.logging import RichHandler
from typer.core import TyperGroup

from farmroute import __version__

INTERRUPTED = "interrupted; nothing written"


class Interrupted(KeyboardInterrupt):
    """Ctrl-C in a command that kept something; the message says what (instead of INTERRUPTED)."""


def _report_interrupt(exc: BaseException | None = None) -> None:
    msg = str(exc) if isinstance(exc, Interrupted) and str(exc) else INTERRUPTED
    if sys.stderr.isatty():
        msg = "\r\033[K" + msg  # over the "^C" (or a progress line) on a terminal
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


class _Group(TyperGroup):
    """The app's commands, with Ctrl-C (SIGINT, KeyboardInterrupt) anywhere in one of them turned
    into one line on stderr and exit code 130. Every output folder is written atomically, so an
    interrupted command leaves no partial folder (``train`` keeps its last checkpoint: Interrupted)."""

    def make_context(self, *args, **kwargs):  # parsing the options
        try:
            return super().make_context(*args, **kwargs)
        except KeyboardInterrupt as exc:
            _report_interrupt(exc)
            raise typer.Exit(130) from None

    def invoke(self, ctx):  # the command itself
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt as exc:
            _report_interrupt(exc)
            raise typer.Exit(130) from None


app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=None,
    cls=_Group,
    help="Plan multi-vehicle field work from field maps: working lines, entrances, routes.",
)
out = Console(soft_wrap=True)
if not out.is_terminal:  # piped: do not squeeze tables into 80 columns
    out = Console(soft_wrap=True, width=160)
err = Console(stderr=True, soft_wrap=True, highlight=False)
log = logging.getLogger("farmroute")


class _PlainFormatter(logging.Formatter):
    def format(self, record):
        level = "" if record.levelno == logging.INFO else record.levelname.lower() + ": "
        return level + record.getMessage()


def _setup_logging(verbose: bool) -> None:
    """Messages to stderr: Rich on a terminal, one plain line each when piped."""
    for h in list(log.handlers):
        log.removeHandler(h)
    if err.is_terminal:
        handler = RichHandler(console=err, show_time=False, show_path=False, markup=False)
    else:
        handler = logging.StreamHandler()  # resolves sys.stderr at emit time
        handler.setFormatter(_PlainFormatter())
    log.addHandler(handler)
    log.setLevel(logging.DEBUG if verbose else logging.INFO)
    log.propagate = False
    from farmroute.cli.options import FLAGS
    from farmroute.errors import use_setting_names

    use_setting_names(FLAGS)


def _version(value: bool):
    if value:
        typer.echo(f"farmroute {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        Optional[bool], typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = None,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="More messages on stderr.")] = False,
):
    _setup_logging(verbose)


def run() -> None:
    """``app()`` for the console script (``farmroute.__main__.main``) and ``python -m farmroute.cli``:
    a Ctrl-C while typer builds the commands is also reported as one line, exit code 130 (in a
    command or while parsing, ``_Group`` does it, under CliRunner too)."""
    try:
        app()
    except KeyboardInterrupt as exc:
        _report_interrupt(exc)
        sys.exit(130)
