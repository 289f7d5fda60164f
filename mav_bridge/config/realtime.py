"""What a boat's daemon can serve in real time: the loader refuses a team file whose decide step has no cost bound.

Every call of the daemon's decision step (``mav_bridge.daemon.decision.decide``) must cost at most 5 ms at
p99 and 20 ms at worst on the 2-core development machine (issue 17; ``benchmarks/bench_decide.py``
measures it). What a call costs is set by work that can be counted from the team file and its site before
anything runs, so the loader counts it and refuses a combination beyond what was measured to fit, with one
line naming the setting and what to change (exit 2). The daemon answers at most
``MAX_ANSWERED_TRACKS`` = 3 intruder tracks (the 3 nearest S, ``decision.most_threatening``), so the
counts take 3 tracks and the telemetry margin of one of them:

- Visibility tests on a non-convex R (``Region.segments_inside``, about 1.5-2 us each plus about 50 us
  per call). The exact margin and the paper law's side maxima take the visibility pieces of S for each
  intruder (``guidance.margin.piece_work``: m + (W + 1) E segments, m reflex vertices, W vertices of
  R's grown rings, E edges of S): once for the telemetry margin, and once per answered track for the
  paper law. The certified law's threat points take the shortest path from each track to P1 and P2
  (at most 2 (1 + m) segments each, twice for one track: its feed-forward look-ahead). The setpoint
  geometry adds a few (``SETPOINT_TESTS``). At most ``MAX_VISIBILITY_TESTS``.
- Piece elements: each such call evaluates every piece at every side end, (pieces x (2 n + 1)) for n
  boats. At most ``MAX_PIECE_ELEMENTS``.
- The certified law's plan for several intruders (``guidance.assign.assign_ours``) prices every
  (slot, boat range, boat) combination for up to 3 tracks: 3 n * n (n + 1) / 2 per split family. At
  most ``MAX_PLAN_ELEMENTS``: n = 30 boats (41,850) is served, n = 31 (46,128) is not (measured:
  p99 4.6 ms at n = 30 with 3 tracks on harbour-breakwater, 5.0-5.4 ms at n = 35, 7.9 ms at n = 40).

- Boats: every call places each team-mate's fix in the frame and ranks them; measured up to
  ``MAX_BOATS`` = 50, and more are refused.

A convex R needs no visibility tests (straight lines, closed forms), whatever v_r and v_i.

The caps are the figures measured to fit on the development machine (benchmarks/bench_decide.py,
README): they are what the loader accepts, not a claim about faster hardware.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError

__all__ = ["check_realtime", "decide_work", "MAX_ANSWERED_TRACKS", "MAX_BOATS", "MAX_VISIBILITY_TESTS",
           "MAX_PIECE_ELEMENTS", "MAX_PLAN_ELEMENTS", "SETPOINT_TESTS"]

#: intruder tracks a decide call answers at most (mav_bridge.daemon.decision.MAX_ANSWERED_TRACKS)
MAX_ANSWERED_TRACKS = 3
#: boats in one team file, at most (what bench_decide measured)
MAX_BOATS = 50
#: segments tested in R per decide call, at most (about 2 ms of a 5 ms call)
MAX_VISIBILITY_TESTS = 1000
#: visibility pieces x side ends evaluated per decide call, at most
MAX_PIECE_ELEMENTS = 40_000
#: (slot, boat range, boat) combinations priced per split family by the certified law's plan, at most
MAX_PLAN_ELEMENTS = 45_000
#: segments the setpoint geometry tests in a call (aim point, standoff and chord checks), at most
SETPOINT_TESTS = 16


def decide_work(region, law: str, n: int) -> dict:
    """The most work one decide call does for this site, law and team size (module notes).

    Returns ``{"visibility_tests", "piece_elements", "plan_elements"}`` (counts), with 3 answered
    tracks and the telemetry margin.

    >>> from guidance import Region
    >>> r = Region([[0, 0], [100, 0], [100, 60], [0, 60]], [[0, 0], [100, 0]])
    >>> decide_work(r, "paper", 5)
    {'visibility_tests': 16, 'piece_elements': 0, 'plan_elements': 0}
    """
    from guidance.margin import piece_work

    q = MAX_ANSWERED_TRACKS
    plan = q * n * n * (n + 1) // 2 if law == "certified" else 0
    if region.is_convex:
        return {"visibility_tests": SETPOINT_TESTS, "piece_elements": 0, "plan_elements": plan}
    w = piece_work(region)
    m = w["nodes"]
    piece_calls = q + 1 if law == "paper" else 1
    threat = 2 * q * 2 * (1 + m) if law == "certified" else 0
    return {"visibility_tests": piece_calls * w["segments"] + threat + SETPOINT_TESTS,
            "piece_elements": piece_calls * w["pieces"] * (2 * n + 1), "plan_elements": plan}


def check_realtime(team, n: int, site, path: Path) -> None:
    """Refuse (``ConfigError``) a team whose decide calls this site cannot serve in real time (module notes)."""
    if n > MAX_BOATS:
        raise ConfigError(
            f"{n} boats cannot be served in real time: every decide call places and ranks each team-mate, and the "
            f"5 ms bound was measured for at most {MAX_BOATS}; use at most {MAX_BOATS} [[boat]] tables (guard the line "
            "with two teams)", file=path, key="boat", value=n)
    work = decide_work(site.region, team.law, n)
    geo = Path(site.geojson_path).name
    if work["plan_elements"] > MAX_PLAN_ELEMENTS:
        n_max = max(m for m in range(1, n + 1)
                    if decide_work(site.region, team.law, m)["plan_elements"] <= MAX_PLAN_ELEMENTS)
        raise ConfigError(
            f"{n} boats with law \"certified\" cannot be served in real time: its plan for up to "
            f"{MAX_ANSWERED_TRACKS} intruders prices {work['plan_elements']:,} (slot, boat range, boat) combinations "
            f"per decide call, more than the {MAX_PLAN_ELEMENTS:,} that fit in 5 ms; use at most {n_max} [[boat]] "
            "tables (guard the line with two teams), or law = \"paper\"", file=path, key="boat", value=n)
    other = decide_work(site.region, "certified", n) if team.law == "paper" else None
    if work["visibility_tests"] > MAX_VISIBILITY_TESTS:
        certified_fits = other is not None and other["visibility_tests"] <= MAX_VISIBILITY_TESTS
        raise ConfigError(
            f"the water region of {geo} is too intricate for real time: a decide call (law \"{team.law}\", "
            f"{MAX_ANSWERED_TRACKS} intruders) tests up to {work['visibility_tests']:,} segments in R, more than the "
            f"{MAX_VISIBILITY_TESTS:,} that fit in 5 ms; simplify the water polygon and keep-out areas (fewer vertices, "
            "fewer reflex corners) or draw S with fewer vertices" + (", or use law = \"certified\"" if certified_fits
                                                                       else ""),
            file=path, key="site.geojson", value=geo)
    if work["piece_elements"] > MAX_PIECE_ELEMENTS:
        n_max = max([m for m in range(1, n + 1)
                     if decide_work(site.region, team.law, m)["piece_elements"] <= MAX_PIECE_ELEMENTS], default=0)
        fewer = f"use at most {n_max} [[boat]] tables, or " if n_max else ""
        certified_fits = other is not None and all(other[key] <= cap for key, cap in (
            ("piece_elements", MAX_PIECE_ELEMENTS), ("visibility_tests", MAX_VISIBILITY_TESTS),
            ("plan_elements", MAX_PLAN_ELEMENTS)))
        raise ConfigError(
            f"{n} boats on the water region of {geo} cannot be served in real time: a decide call (law "
            f"\"{team.law}\") evaluates {work['piece_elements']:,} (visibility piece, side end) pairs, more than the "
            f"{MAX_PIECE_ELEMENTS:,} that fit in 5 ms; {fewer}simplify the water polygon (fewer vertices)"
            + (", or use law = \"certified\"" if certified_fits else ""),
            file=path, key="boat", value=n)
