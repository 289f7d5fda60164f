"""Soak: the loopback team through a long run with intruders arriving at random.

One mock world and one daemon per boat run for ``sim_s`` simulated seconds;
the intruder actor respawns a new intruder after each outcome (faults file
``[soak]``). The supervisor samples every daemon's resident memory while it
runs and reads each daemon's exit counters (periods, missed periods) at the
end. Reported: RSS at start and end, missed periods (setpoint gaps longer than
the team file's ``setpoint_gap_tolerance_s``, counted by the daemons and, as
the truth, by the mock autopilots from the setpoints they accepted), late
control ticks (a scheduling diagnostic), unhandled exceptions, intruders seen
and their outcomes.
"""

from __future__ import annotations

import time
from pathlib import Path

import psutil
import tomli_w

from .loopback import RunSpec, run_world

__all__ = ["run_soak", "respawn_distance_m"]


class _Quiet:
    def update(self, text: str) -> None:
        pass


def respawn_distance_m(site, most_m: float = 300.0) -> float:
    """How far from S a respawned intruder appears at least: ``most_m``, or on a small site half
    the largest distance of the water region's vertices from S (so such points exist)."""
    from shapely.geometry import LineString, Point

    s_line = LineString(site.boundary.vertices)
    far = max(s_line.distance(Point(p)) for p in site.region.polygon.exterior.coords)
    return round(min(most_m, 0.5 * far), 1)


def run_soak(team_cfg, base: dict, folder: Path, speedup: float, sim_s: float, seed: int,
             progress=None) -> dict:
    """Run the soak; ``progress(text)``, when given, hears how far it is (simulated seconds, the
    daemons' largest resident memory) every tenth of the expected wall time, but at least once a
    minute and at most every 5 s."""
    progress_every_s = max(5.0, min(60.0, sim_s / speedup / 10.0))
    folder.mkdir(parents=True, exist_ok=True)
    faults = folder / "faults.toml"
    faults.write_text(tomli_w.dumps({"soak": {"respawn": True, "delay_s": [10.0, 60.0],
                                              "min_distance_m": respawn_distance_m(team_cfg.site)}}))
    spec = RunSpec("greedy", "certified", folder, label="soak",
                   mock_args=["--seed", str(seed), "--faults", str(faults)])
    rss: dict[str, list[tuple[float, float]]] = {}
    last = {"t": 0.0, "said": time.monotonic()}

    def on_poll(ctx):
        now = time.monotonic()
        if now - last["t"] < 5.0:
            return
        last["t"] = now
        for bid, child in ctx.daemons.items():
            try:
                mb = psutil.Process(child.popen.pid).memory_info().rss / 2**20
            except psutil.Error:
                continue
            rss.setdefault(bid, []).append((ctx.sim_t_s or 0.0, mb))
        if progress is not None and now - last["said"] >= progress_every_s:
            last["said"] = now
            latest = [v[-1][1] for v in rss.values() if v]
            mem = f", daemons' memory up to {max(latest):.1f} MB" if latest else ""
            progress(f"soak: {ctx.sim_t_s or 0.0:.0f} / {sim_s:.0f} s simulated{mem}")

    raw = run_world(spec, team_cfg, base, speedup, sim_s, _Quiet(), on_poll=on_poll)
    stats = raw["daemon_stats"]
    ap_stats = raw["results"].get("boats", {})
    tol_s = float(team_cfg.team.setpoint_gap_tolerance_s)
    # RSS "at start": the first sample after a minute of simulated time (imports and caches done)
    start = {b: next((mb for t, mb in v if t >= 60.0), v[0][1]) for b, v in rss.items() if v}
    end = {b: v[-1][1] for b, v in rss.items() if v}
    outcomes: dict[str, int] = {}
    for rec in raw["results"].get("intruders", []):
        outcomes[rec.get("outcome")] = outcomes.get(rec.get("outcome"), 0) + 1
    misses = sorted(round(float(r["miss_m"]), 1) for r in raw["results"].get("intruders", [])
                    if r.get("miss_m") is not None)
    text = "".join(p.read_text(errors="replace") for p in folder.glob("*.log"))
    return {
        "sim_s": sim_s,
        "speedup": speedup,
        "wall_s": round(raw["wall_s"], 1),
        "intruders": sum(outcomes.values()),
        "outcomes": outcomes,
        # TRUE misses of the intruders that reached S. Not bounded by the certificate: a respawned
        # intruder sets off 10-60 s after it appears, often before the boats are back in formation
        "misses_m": misses,
        "rss_mb": {b: {"start": round(start[b], 1), "end": round(end[b], 1)} for b in end},
        "rss_start_mb": max(start.values(), default=0.0),
        "rss_end_mb": max(end.values(), default=0.0),
        "periods": sum(int(s.get("periods", 0)) for s in stats.values()),
        # ticks more than half a period late (a diagnostic of scheduling on this machine)
        "late_ticks": sum(int(s.get("late_ticks", 0)) for s in stats.values()),
        # the criterion: setpoint gaps beyond [team] setpoint_gap_tolerance_s, as the daemons
        # measured them and as the autopilots saw them
        "gap_tolerance_s": tol_s,
        "missed_periods": sum(int(s.get("setpoint_gaps_over_tolerance", 0)) for s in stats.values()),
        "daemon_gap_max_s": max((float(s.get("setpoint_gap_max_s", 0.0)) for s in stats.values()), default=0.0),
        "autopilot_gaps_over_tolerance": sum(sum(1 for g in b.get("setpoint_gaps_long_s", []) if g > tol_s)
                                             for b in ap_stats.values()),
        "autopilot_gap_max_s": max((b.get("setpoint_gap_max_ms", 0) / 1e3 for b in ap_stats.values()),
                                   default=0.0),
        "unhandled_exceptions": text.count("Traceback (most recent call last)"),
        # did the mock keep up with the speed-up (sitl_mock World.harness; cmd_faults.harness_ok)
        "harness": raw["results"].get("harness") or {},
    }
