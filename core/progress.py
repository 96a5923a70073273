"""Progress and cancel for long core work, without knowing about QGIS.

A stage receives a `Progress` and calls `update(fraction)` inside its long
loops; the Processing layer builds one from a QgsProcessingFeedback.
"""
from __future__ import annotations

from typing import Callable, Optional

from .errors import Canceled


class Progress:
    """Reports a fraction in [0, 1] of the work done and raises Canceled on request."""

    def __init__(
        self,
        report: Optional[Callable[[float], None]] = None,
        is_canceled: Optional[Callable[[], bool]] = None,
        log: Optional[Callable[[str], None]] = None,
        start: float = 0.0,
        end: float = 1.0,
    ):
        self._report = report
        self._is_canceled = is_canceled
        self._log = log
        self._start = start
        self._end = end

    def update(self, fraction: float) -> None:
        """Report `fraction` of this part done; raise Canceled when the user asked to stop."""
        if self._report is not None:
            f = min(max(float(fraction), 0.0), 1.0)
            self._report(self._start + (self._end - self._start) * f)
        self.check()

    def check(self) -> None:
        if self._is_canceled is not None and self._is_canceled():
            raise Canceled()

    def info(self, message: str) -> None:
        if self._log is not None:
            self._log(message)

    def part(self, start: float, end: float) -> "Progress":
        """A Progress for the sub-range [start, end] of this one (fractions of it)."""
        span = self._end - self._start
        return Progress(self._report, self._is_canceled, self._log,
                        self._start + span * start, self._start + span * end)


NO_PROGRESS = Progress()
