"""Simulated clocks for the mock world (STYLE: physics on an injected clock).

Physics and the autopilot state machines only ever see ``now_s()`` and the
``dt_s`` they are stepped with; neither reads the wall clock. ``SimClock`` is
the one place that looks at ``time.monotonic`` (through an injectable
``wall`` function) and turns wall time into simulated time with a speedup
factor. It advances only when the world calls ``tick()``, and by at most
``max_step_s`` per tick: a stalled machine slows the simulation down instead
of making simulated time jump (a jump would fire every timeout at once).
``ManualClock`` is advanced by hand (unit tests, benchmarks).
"""

from __future__ import annotations

import time
from typing import Callable

__all__ = ["SimClock", "ManualClock"]


class SimClock:
    """Simulated time driven by the wall clock times ``speedup``.

    Parameters
    ----------
    speedup : float
        Simulated seconds per wall second (> 0). 1 is real time.
    max_step_s : float
        Largest simulated step one ``tick()`` may take (seconds).
    wall : callable
        Monotonic wall clock in seconds (injectable for tests).

    Examples
    --------
    >>> t = iter([0.0, 0.5, 10.0])
    >>> c = SimClock(4.0, max_step_s=3.0, wall=lambda: next(t))
    >>> c.tick(), c.now_s()          # 0.5 s wall at 4x
    (2.0, 2.0)
    >>> c.tick(), c.now_s()          # a 9.5 s stall advances only max_step_s
    (3.0, 5.0)
    """

    def __init__(self, speedup: float = 1.0, *, max_step_s: float = 0.25,
                 wall: Callable[[], float] = time.monotonic):
        if not (speedup > 0.0) or speedup != speedup or speedup == float("inf"):
            raise ValueError(f"speedup must be a finite number > 0 (got {speedup!r})")
        if not max_step_s > 0.0:
            raise ValueError(f"max_step_s must be > 0 (got {max_step_s!r})")
        self.speedup = float(speedup)
        self.max_step_s = float(max_step_s)
        self._wall = wall
        self._last_wall = wall()
        self._t_s = 0.0
        #: simulated seconds lost to stalls (wall time the clock refused to follow)
        self.lag_s = 0.0

    def now_s(self) -> float:
        """Current simulated time in seconds since the clock was made."""
        return self._t_s

    def tick(self) -> float:
        """Advance simulated time to follow the wall clock; return the step in seconds."""
        w = self._wall()
        dt = max(0.0, (w - self._last_wall) * self.speedup)
        self._last_wall = w
        return self._step(dt)

    def _step(self, dt: float) -> float:
        """Move simulated time on by ``dt`` but at most ``max_step_s`` (the rest is ``lag_s``); the step."""
        if dt > self.max_step_s:
            self.lag_s += dt - self.max_step_s
            dt = self.max_step_s
        self._t_s += dt
        return dt

    def wall_delay_s(self, sim_s: float) -> float:
        """Wall seconds that correspond to ``sim_s`` simulated seconds."""
        return max(0.0, sim_s) / self.speedup


class ManualClock:
    """A clock advanced by hand: ``advance(dt_s)``; ``tick()`` returns the pending step.

    Examples
    --------
    >>> c = ManualClock()
    >>> c.advance(0.5); c.now_s()
    0.5
    """

    speedup = 1.0

    def __init__(self, t0_s: float = 0.0):
        self._t_s = float(t0_s)
        self._pending_s = 0.0

    def now_s(self) -> float:
        return self._t_s

    def advance(self, dt_s: float) -> None:
        if dt_s < 0:
            raise ValueError(f"cannot go back in time (dt_s={dt_s})")
        self._t_s += dt_s
        self._pending_s += dt_s

    def tick(self) -> float:
        dt, self._pending_s = self._pending_s, 0.0
        return dt

    def wall_delay_s(self, sim_s: float) -> float:
        return max(0.0, sim_s)
