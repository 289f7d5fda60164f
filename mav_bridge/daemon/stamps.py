"""How late a link delivers: the backlog of a sender's stamped messages, from the stamps alone.

The autopilot stamps every GLOBAL_POSITION_INT with its own boot clock
(``time_boot_ms``). The daemon's clock and the autopilot's have an unknown
offset, so one stamp says nothing about the delay; their difference does over
time. For a message handled at daemon time ``now`` with stamp ``t``,
``o = now - t`` is the transit plus a fixed offset. Its least value over a
window is the best transit the link has shown; how far ``o`` is above that is
the message's extra delay: a queue in the link or a reader that fell behind
(a starved companion computer, a serial link over its bandwidth). A fix that
arrives now but was sampled 2 s ago is 2 s old, if both clocks run at the same
rate: an autopilot clock slower than the caller's (SITL or a lockstep
simulator below real time) grows ``o`` the same way. The daemon therefore logs
the delay and does not act on it.

Limits, by design:

- The baseline is the least ``o`` over the last ``window_s`` (600 s), kept as
  per-``bucket_s`` minima: a clock drift of 100 ppm between the two boards
  adds at most 60 ms; a backlog that stays longer than the window becomes the
  new baseline and is no longer seen.
- A stamp that goes back by more than a second (the autopilot rebooted)
  starts a new baseline; a stamp that does not advance (a duplicate, or a
  sender that does not stamp) changes nothing.

Pure bookkeeping: the caller passes its own clock's ``now`` (seconds).
"""

from __future__ import annotations

from collections import deque

__all__ = ["BacklogMeter"]


class BacklogMeter:
    """Extra delay of a stamped stream over the best transit it has shown recently.

    Parameters
    ----------
    window_s : float
        How long the best transit is remembered (seconds of the caller's clock).
    bucket_s : float
        Resolution of that memory.

    Examples
    --------
    >>> m = BacklogMeter()
    >>> [round(m.update(now, stamp), 3) for now, stamp in [(10.0, 0), (10.1, 100), (10.2, 200)]]
    [0.0, 0.0, 0.0]
    >>> round(m.update(11.5, 300), 3)     # sampled at 300 ms, handled 1.2 s later than the others
    1.2
    >>> m.update(11.6, 300)               # the same stamp again (a duplicate): unchanged
    1.2
    >>> m.update(12.0, 50)                # the stamps went back: the sender rebooted, new baseline
    0.0
    """

    def __init__(self, window_s: float = 600.0, bucket_s: float = 10.0):
        if not (window_s > 0 and 0 < bucket_s <= window_s):
            raise ValueError(f"need 0 < bucket_s <= window_s (got {bucket_s}, {window_s})")
        self.window_s = float(window_s)
        self.bucket_s = float(bucket_s)
        self._buckets: deque[list[float]] = deque()     # [bucket start (now), least o in it]
        self._last_stamp_ms: int | None = None
        self._delay_s = 0.0
        #: the largest delay measured so far (s)
        self.max_delay_s = 0.0

    @property
    def delay_s(self) -> float:
        """The delay of the last stamped message (s, >= 0)."""
        return self._delay_s

    def update(self, now_s: float, stamp_ms: int) -> float:
        """Take one message handled at ``now_s`` with the sender's ``stamp_ms``; return its delay (s)."""
        stamp_ms = int(stamp_ms)
        last = self._last_stamp_ms
        if last is not None and stamp_ms == last:
            return self._delay_s
        if last is not None and stamp_ms + 1000 < last:
            self._buckets.clear()                       # the sender rebooted (or its clock jumped)
        self._last_stamp_ms = stamp_ms
        o = float(now_s) - stamp_ms / 1000.0
        b = self._buckets
        if b and now_s - b[-1][0] < self.bucket_s:
            b[-1][1] = min(b[-1][1], o)
        else:
            b.append([float(now_s), o])
        while b and now_s - b[0][0] > self.window_s:
            b.popleft()
        base = min(v for _, v in b)
        self._delay_s = max(0.0, o - base)
        self.max_delay_s = max(self.max_delay_s, self._delay_s)
        return self._delay_s
