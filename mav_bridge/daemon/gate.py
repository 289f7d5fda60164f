"""The AIS plausibility gate: is a new report of an intruder believable against its track?

The daemon calls :func:`gate_track` on every AIS_VESSEL it takes; the decision step sees only
the tracks the gate accepted. Pure: no clock; times are the reports' arrival times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from .model import DecisionConfig, Track

__all__ = ["TrackGate", "GateVerdict", "gate_track"]


@dataclass(frozen=True)
class TrackGate:
    """What the plausibility gate knows of one MMSI: the accepted track and the run of
    consecutive rejected reports that agree with each other (a candidate new truth)."""

    track: Track
    pending: tuple = ()
    rejected: int = 0                   # reports rejected so far (this MMSI)


class GateVerdict(NamedTuple):
    gate: TrackGate
    verdict: str                        # new | accepted | rejected | confirmed
    implied_speed_m_s: float            # distance from the accepted track / interval (nan: new)
    allowed_m: float                    # the distance the gate allowed (nan: new)
    distance_m: float




def _track_xy(cfg: DecisionConfig, t: Track):
    return np.asarray(cfg.frame.to_local(t.lon_deg, t.lat_deg), dtype=float).reshape(2)


def gate_track(cfg: DecisionConfig, gate: TrackGate | None, report: Track) -> GateVerdict:
    """AIS plausibility gate: is a new report of an intruder believable against its accepted track?

    An intruder cannot move faster than v_i (the threat model, DESIGN sec. 2), so
    between the accepted track (time t0) and a report at t the distance is at most
    v_i (t - t0) plus position noise. The gate allows
    ``d_max = gate.speed_factor * v_i * max(t - t0, 0) + gate.noise_m``; a report
    farther away is *rejected* (the accepted track stays: a spoofed jump is not taken
    as truth). Rejected reports that agree with each other (each within ``d_max`` of
    the previous one, same rule) accumulate; ``gate.confirm_n`` of them in a row
    *confirm* the new position (it was the accepted track that was wrong, or the
    intruder really reappeared elsewhere): the lock-out is bounded. A previous track
    older than ``timing.track_timeout_s`` is forgotten (the report is *new*). A report
    without a valid velocity gets the velocity of the last two accepted reports
    (when at least 0.2 s apart).

    Pure: no clock; times are the reports' arrival times.

    Returns
    -------
    GateVerdict
        ``(gate, verdict, implied_speed_m_s, allowed_m, distance_m)``; ``gate.track``
        is the track to use.
    """
    nan = math.nan
    if gate is None or report.t_s - gate.track.t_s > cfg.timing.track_timeout_s:
        return GateVerdict(TrackGate(report, (), 0 if gate is None else gate.rejected), "new", nan, nan, nan)

    def allowed(dt):
        return cfg.gate.speed_factor * cfg.v_i_m_s * max(dt, 0.0) + cfg.gate.noise_m

    prev = gate.track
    p_new = _track_xy(cfg, report)
    dt = report.t_s - prev.t_s
    d = float(np.hypot(*(p_new - _track_xy(cfg, prev))))
    d_max = allowed(dt)
    implied = d / dt if dt > 1e-6 else (0.0 if d == 0.0 else math.inf)
    if d <= d_max:
        return GateVerdict(TrackGate(_with_velocity(cfg, prev, report), (), gate.rejected), "accepted",
                           implied, d_max, d)
    pending = gate.pending
    if pending:
        last = pending[-1]
        dp = float(np.hypot(*(p_new - _track_xy(cfg, last))))
        pending = pending + (report,) if dp <= allowed(report.t_s - last.t_s) else (report,)
    else:
        pending = (report,)
    if len(pending) >= cfg.gate.confirm_n:
        return GateVerdict(TrackGate(_with_velocity(cfg, pending[-2], report), (), gate.rejected + 1),
                           "confirmed", implied, d_max, d)
    return GateVerdict(TrackGate(prev, pending, gate.rejected + 1), "rejected", implied, d_max, d)


def _with_velocity(cfg: DecisionConfig, prev: Track, report: Track) -> Track:
    """``report``, its velocity from ``prev`` -> ``report`` when it has none of its own."""
    if report.has_velocity:
        return report
    dt = report.t_s - prev.t_s
    if dt < 0.2:
        return replace(report, vn_m_s=prev.vn_m_s, ve_m_s=prev.ve_m_s)
    dx, dy = (_track_xy(cfg, report) - _track_xy(cfg, prev)) / dt
    vn, ve = cfg.frame.grid_to_true_cell(report.lon_deg, report.lat_deg, dx, dy)
    sp = math.hypot(vn, ve)
    if sp > cfg.v_i_m_s:                  # noise over a short interval: never faster than v_i
        vn, ve = vn * cfg.v_i_m_s / sp, ve * cfg.v_i_m_s / sp
    return replace(report, vn_m_s=vn, ve_m_s=ve)
