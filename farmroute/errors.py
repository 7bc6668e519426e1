"""Errors the command line reports without a traceback — bad input (exit code 2), a fallback
refused with --no-fallback (exit code 1) — and how messages quote a library's error.

The library never names a command-line flag: a message refers to a setting as ``{opt:NAME}``
(``NAME`` the keyword of the library function that takes it, or see :data:`KEYWORDS`).
:meth:`InputError.render` fills these in — with the keyword for a library caller (``str(exc)``),
with the flag (``--width``) on the command line, which passes its own names."""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from pathlib import Path

# A message names a setting as {opt:NAME}: for a library caller that is the keyword ``NAME`` of
# the function that takes it, except where the keyword is spelled otherwise (below). The command
# line maps every NAME to its flag (farmroute.cli.options.FLAGS; a test checks each NAME used).
KEYWORDS = {
    "crs": "source_crs",
    "remove_vehicle": "remove",
    "force": "force=True",
    "no_fallback": "allow_fallback=False",
    "format": "formats",
    "set": "set_",
    "no_free_travel": "free_travel=False",
    "fractions": "at",
}
_OPT = re.compile(r"\{opt:(\w+)\}")


def render_settings(text: str, names: Mapping[str, str] | None = None) -> str:
    """``text`` with every ``{opt:NAME}`` replaced by ``names[NAME]`` (default: the library keyword)."""

    def name(m: re.Match) -> str:
        key = m.group(1)
        return (names or {}).get(key) or KEYWORDS.get(key, key)

    return _OPT.sub(name, text)


_names: dict[str, str] = {}  # how warnings name settings: the command line sets its flags


def use_setting_names(names: Mapping[str, str]) -> None:
    """Warnings logged by farmroute name settings by ``names`` from now on (the command line
    passes its flags); by default by the library keyword."""
    _names.clear()
    _names.update(names)


class _SettingNames(logging.Filter):
    """Fills in ``{opt:NAME}`` in farmroute's log messages (a warning names a setting like an error)."""

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if "{opt:" in text:
            record.msg, record.args = render_settings(text, _names), ()
        return True


logging.getLogger("farmroute").addFilter(_SettingNames())


class InputError(Exception):
    """Bad input from the user: names the file, the item and the fix.

    ``param`` is the setting at fault (a NAME as in ``{opt:NAME}``): it becomes the item. The
    message is complete on its own; the CLI prints :meth:`render` with its flag names and exits
    with code 2.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        item: str | None = None,
        fix: str | None = None,
        param: str | None = None,
    ):
        self.path = str(path) if path is not None else None
        self.param = param
        self._item = item if item is not None else (f"{{opt:{param}}}" if param else None)
        self._fix = fix
        self._message = message
        super().__init__(self.render())

    @property
    def item(self) -> str | None:
        return render_settings(self._item) if self._item else None

    @property
    def fix(self) -> str | None:
        return render_settings(self._fix) if self._fix else None

    @property
    def reason(self) -> str:
        return render_settings(self._message)

    def render(self, names: Mapping[str, str] | None = None) -> str:
        """The whole message, settings named by ``names`` (NAME → how to show it)."""
        item = render_settings(self._item, names) if self._item else None
        where = ": ".join(p for p in (self.path, item) if p)
        message = render_settings(self._message, names)
        text = f"{where}: {message}" if where else message
        if self._fix:
            text = text.rstrip(".") + f". Fix: {render_settings(self._fix, names)}."
        return text


class FallbackRefused(RuntimeError):
    """The solver asked for could not plan and the caller refused a fallback (``--no-fallback``)."""

    def __init__(self, asked: str, to: str, reason: str):
        self.asked, self.to, self.reason = asked, to, reason
        super().__init__(self.render())

    def render(self, names: Mapping[str, str] | None = None) -> str:
        return render_settings(
            f"solver {self.asked} did not plan: {self.reason} (it would have fallen back to {self.to}; "
            "{opt:no_fallback} refuses that)",
            names,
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
