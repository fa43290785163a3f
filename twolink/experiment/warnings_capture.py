"""Library warnings raised during a run: caught, counted, recorded in the summary, shown in one line.

scipy, numpy and matplotlib report trouble with `warnings.warn`, which prints the source file
and line of the library to stderr, mixed into the run's output and lost from its record. Inside
`capture_warnings` every warning is instead collected (one entry per source, category and
message); the runner writes them to ``summary.json`` under ``warnings`` and
prints each as one line. Captures nest: an inner one (a sweep point) also reports to the outer
one (the sweep).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["CaughtWarning", "WarningLog", "capture_warnings", "caught_warnings", "warning_source"]

_MAX_MESSAGE = 200  # characters kept of a warning's first line


@dataclass
class CaughtWarning:
    """One kind of warning seen during a run.

    Attributes
    ----------
    source : str
        The package that issued it (``scipy``, ``numpy``, ``twolink``, ...).
    category : str
        The warning class (``UserWarning``, ``RuntimeWarning``, ...).
    message : str
        Its first line, shortened to 200 characters.
    """

    source: str
    category: str
    message: str

    def line(self) -> str:
        """``scipy: UserWarning: ...``: one line for the terminal."""
        return f"{self.source}: {self.category}: {self.message}"

    def record(self) -> dict[str, Any]:
        """The JSON-safe entry of ``summary.json``'s ``warnings`` list."""
        return {"source": self.source, "category": self.category, "message": self.message}


#: The twolink package's directory (a warning issued from a file inside it is twolink's).
_PACKAGE = Path(__file__).resolve().parent.parent


def warning_source(filename: str) -> str:
    """The package a warning came from, judged by the file that issued it."""
    parts = Path(filename).parts
    for marker in ("site-packages", "dist-packages"):
        if marker in parts and parts.index(marker) + 1 < len(parts):
            return Path(parts[parts.index(marker) + 1]).stem
    try:
        Path(filename).resolve().relative_to(_PACKAGE)
        return "twolink"
    except (OSError, ValueError):
        return Path(filename).stem or "python"


class WarningLog:
    """The warnings of one capture, in the order first seen."""

    def __init__(self) -> None:
        self._seen: dict[tuple[str, str, str], CaughtWarning] = {}

    def add(self, message: Warning | str, category: type[Warning], filename: str) -> None:
        """Record one warning (a repeat of one already recorded is dropped)."""
        text = str(message).strip().splitlines()[0] if str(message).strip() else category.__name__
        if len(text) > _MAX_MESSAGE:
            text = text[: _MAX_MESSAGE - 3] + "..."
        key = (warning_source(filename), category.__name__, text)
        self._seen.setdefault(key, CaughtWarning(*key))

    @property
    def warnings(self) -> list[CaughtWarning]:
        return list(self._seen.values())

    def records(self) -> list[dict[str, Any]]:
        """Entries for ``summary.json``."""
        return [w.record() for w in self._seen.values()]

    def lines(self) -> list[str]:
        """One line per kind of warning."""
        return [w.line() for w in self._seen.values()]

    def __len__(self) -> int:
        return len(self._seen)


_ACTIVE: list[WarningLog] = []


@contextmanager
def capture_warnings() -> Iterator[WarningLog]:
    """Collect every warning issued inside the block into a `WarningLog` instead of printing it.

    The filters in force are kept (a warning they ignore stays ignored; one they turn into an
    error still raises); ``warnings.showwarning`` is restored on exit. Warnings are also passed
    to an enclosing capture.
    """
    log = WarningLog()
    with warnings.catch_warnings():
        outer = warnings.showwarning

        def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                 file: Any = None, line: str | None = None) -> None:
            log.add(message, category, filename)
            if getattr(outer, "_twolink_capture", False):
                outer(message, category, filename, lineno, file, line)

        show._twolink_capture = True  # type: ignore[attr-defined]
        warnings.showwarning = show
        _ACTIVE.append(log)
        try:
            yield log
        finally:
            _ACTIVE.remove(log)


def caught_warnings() -> list[dict[str, Any]]:
    """The records of the innermost active capture so far (``[]`` outside any capture)."""
    return _ACTIVE[-1].records() if _ACTIVE else []
