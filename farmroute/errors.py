"""Errors that the command line reports as bad input (exit code 2, no traceback)."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """Bad input from the user: names the file, the item and the fix.

    The message is complete on its own; the CLI prints it as is and exits with code 2.
    """

    def __init__(self, message: str, *, path: str | Path | None = None, item: str | None = None,
                 fix: str | None = None):
        self.path = str(path) if path is not None else None
        self.item = item
        self.fix = fix
        self.reason = message
        where = ": ".join(p for p in (self.path, item) if p)
        text = f"{where}: {message}" if where else message
        if fix:
            text = text.rstrip(".") + f". Fix: {fix}."
        super().__init__(text)
