"""The daemon's clock: the one time source its behaviour runs on.

Every timeout, rate and input stamp of the daemon is read from one :class:`Clock`,
given to :class:`mav_bridge.daemon.app.Daemon` when it is built (the command line
builds the real one; a test gives a clock it drives by hand).
"""

from __future__ import annotations

import asyncio
import time

__all__ = ["Clock"]


class Clock:
    """Monotonic seconds times ``scale`` (simulation speed-up: with ``--clock-scale X`` every rate
    and timeout runs X times faster, to match a mock running at ``--speedup X``)."""

    def __init__(self, scale: float = 1.0):
        if not scale > 0:
            raise ValueError(f"clock scale must be > 0, got {scale}")
        self.scale = float(scale)

    def now(self) -> float:
        return time.monotonic() * self.scale

    def shared_offset_s(self) -> float:
        """Add to :meth:`now` to get the time every daemon shares: Unix time times ``scale``
        (boats' clocks synchronised by GPS / NTP; on one machine exactly). The one place the
        daemon reads the calendar clock: team-mates stamp their fixes on it."""
        return (time.time() - time.monotonic()) * self.scale

    async def sleep(self, dt_s: float) -> None:
        await asyncio.sleep(max(dt_s, 0.0) / self.scale)
