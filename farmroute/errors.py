"""Errors the command line reports without a traceback — bad input (exit code 2), a fallback
refused with --no-fallback (exit code 1) — and how messages quote a library's error."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """Bad input from the user: names the file, the item and the fix.

    The message is complete on its own; the CLI prints it as is and exits with code 2.
    """

    def __init__(
        self, message: str, *, path: str | Path | None = None, item: str | None = None, fix: str | None = None
    ):
        self.path = str(path) if path is not None else None
        self.item = item
        self.fix = fix
        self.reason = message
        where = ": ".join(p for p in (self.path, item) if p)
        text = f"{where}: {message}" if where else message
        if fix:
            text = text.rstrip(".") + f". Fix: {fix}."
        super().__init__(text)


class FallbackRefused(RuntimeError):
    """The solver asked for could not plan and the caller refused a fallback (``--no-fallback``)."""

    def __init__(self, asked: str, to: str, reason: str):
        self.asked, self.to, self.reason = asked, to, reason
        super().__init__(
            f"solver {asked} did not plan: {reason} (it would have fallen back to {to}; --no-fallback refuses that)"
        )


def summarise_error(exc: BaseException | str, limit: int = 240) -> str:
    """A library's error for a message: whole when short, else shortened at a word boundary
    (never mid-word), one line, with its type name."""
    text = exc if isinstance(exc, str) else str(exc)
    text = " ".join(text.split())
    if len(text) > limit and " " in text[:limit]:  # one long token (a path) stays whole
        text = text[:limit].rsplit(" ", 1)[0].rstrip(",;:") + " …"
    if isinstance(exc, BaseException):
        text = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return text
