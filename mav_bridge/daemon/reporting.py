"""What the daemon reports: its counters (:class:`Stats`) and its log line format (:class:`EventFormatter`)."""

from __future__ import annotations

import logging
import statistics
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Stats", "EventFormatter"]


@dataclass
class Stats:
    """Counters a benchmark or a test can read (and the daemon logs at exit)."""

    periods: int = 0
    late_ticks: int = 0                  # control ticks more than half a period late (diagnostic)
    #: intervals between two setpoints of one streaming run longer than setpoint_gap_tolerance_s
    setpoint_gaps_over_tolerance: int = 0
    setpoint_gap_max_s: float = 0.0      # the longest such interval, simulated s
    setpoints_sent: int = 0
    positions_sent: int = 0
    suppressed_stale: int = 0
    proof_of_life_sent: int = 0          # PX4, not engaged: zero-velocity setpoints
    inputs_rejected: int = 0             # position / AIS reports out of range (ignored)
    #: own GLOBAL_POSITION_INT at exactly (0, 0): the autopilot has no position yet (ArduPilot sends
    #: these before its GPS fix, DESIGN sec. 7); ignored without a warning
    no_fix_reports: int = 0
    fixes_in: int = 0
    #: the largest extra delay of the autopilot's stamped fixes (s; stamps.BacklogMeter)
    own_fix_delay_max_s: float = 0.0
    mates_in: int = 0
    tracks_in: int = 0
    tracks_rejected: int = 0             # AIS reports refused by the plausibility gate
    tracks_confirmed: int = 0            # jumps accepted after track_confirm_n agreeing reports
    #: own fix arrival -> first setpoint using it (wall seconds; last 10 000)
    latency_s: deque = field(default_factory=lambda: deque(maxlen=10_000))
    #: wall seconds between control ticks (last 10 000)
    tick_intervals_s: deque = field(default_factory=lambda: deque(maxlen=10_000))
    #: measured transit of team-mates' fixes (daemon-clock seconds; last 10 000)
    mate_transit_s: deque = field(default_factory=lambda: deque(maxlen=10_000))

    def summary(self) -> dict:
        out = {k: getattr(self, k) for k in ("periods", "late_ticks", "setpoint_gaps_over_tolerance",
                                             "setpoint_gap_max_s", "setpoints_sent", "positions_sent",
                                             "proof_of_life_sent", "suppressed_stale", "fixes_in",
                                             "own_fix_delay_max_s", "mates_in",
                                             "tracks_in", "tracks_rejected", "tracks_confirmed",
                                             "inputs_rejected", "no_fix_reports")}
        if self.latency_s:
            lat = sorted(self.latency_s)
            out["latency_median_ms"] = 1e3 * statistics.median(lat)
            out["latency_p99_ms"] = 1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))]
        if len(self.tick_intervals_s) > 2:
            iv = np.asarray(self.tick_intervals_s)
            dev = np.abs(iv - np.median(iv))
            out["tick_interval_ms_median"] = 1e3 * float(np.median(iv))
            out["tick_jitter_ms_p99"] = 1e3 * float(np.quantile(dev, 0.99))
            out["tick_jitter_ms_max"] = 1e3 * float(dev.max())
        if self.mate_transit_s:
            out["mate_transit_ms_median"] = 1e3 * statistics.median(self.mate_transit_s)
        out["cpu_s"] = time.process_time()       # a measurement: CPU used by this process
        return out


class EventFormatter(logging.Formatter):
    """One structured line per record: ``t=... level=... boat=... event=... key=value ... msg="..."``."""

    def format(self, record: logging.LogRecord) -> str:
        fields = getattr(record, "fields", {}) or {}
        parts = [f"t={time.strftime('%Y-%m-%dT%H:%M:%S', time.gmtime(record.created))}."
                 f"{int(record.msecs):03d}Z", f"level={record.levelname}"]
        for k, v in fields.items():
            parts.append(f"{k}={_fmt(v)}")
        parts.append(f"msg={_fmt(record.getMessage())}")
        if record.exc_info:
            parts.append(f"exc={_fmt(self.formatException(record.exc_info))}")
        return " ".join(parts)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    s = str(v)
    if not s or any(c in s for c in ' "=\n'):
        return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    return s
