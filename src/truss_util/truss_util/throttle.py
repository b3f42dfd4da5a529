"""Rate limit for repeated log lines (pure: no rclpy).

A node that rejects bad input logs why; a publisher sending garbage at 100 Hz must not flood the
log. :class:`ReasonThrottle` lets a text through at most once per ``period`` wall seconds per
*reason*: the text with its numbers masked, so "cycle 812 is 40 ahead" and "cycle 813 is 41
ahead" are one reason.
"""
from __future__ import annotations

import math
import re
import time
from collections.abc import Callable

__all__ = ['ReasonThrottle']

_NUMBERS = re.compile(r'[-+0-9.e()]+')


class ReasonThrottle:
    """``throttle(text)`` is True when ``text`` should be logged now.

    Parameters
    ----------
    period : float
        Wall seconds between two lines of the same reason.
    clock : callable, optional
        Monotonic wall clock [s] (default ``time.monotonic``).
    """

    def __init__(self, period: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.period = float(period)
        self._clock = clock
        self._last: dict[str, float] = {}

    def __call__(self, text: str) -> bool:
        key = _NUMBERS.sub('#', text)
        now = self._clock()
        if now - self._last.get(key, -math.inf) >= self.period:
            self._last[key] = now
            return True
        return False
