"""`usv-intercept faults`: the fault campaign, measured, with a reliability report.

One module: the campaign's matrix, its per-cell evaluation and its report read the same cell
records; the parts that stand alone (fuzz, mutations, signing check, soak) are modules of their own.

Each cell of the matrix is one full intrusion on the loopback team (mock
world, radio hub, intruder actor, one daemon process per boat) with a fixed
seed and one fault: radio loss and latency (with jitter and duplication), GPS
noise, a daemon killed mid-run, an autopilot link cut for 5 s, the intruder
track missing for 5 s, a spoofed AIS jump, a track that goes stale. For each
cell it reports the TRUE miss (from the mock) against the certificate, the
outcome, whether every boat stayed safe, setpoints sent and missed periods,
unhandled exceptions, and for the lost boat how long the others took to
re-rank. Hostile input (fuzzed MAVLink, malformed configuration files) and a
soak (intruders arriving at random for an hour of simulated time) complete it.

Writes faults.json, faults.md (a table and a short reading) and faults.png
(miss against radio loss and latency).

The campaign checks its own harness: a host too slow for the speed-up shows
first in the mock, which then reads its sockets late, so its autopilots act
on setpoints seconds old (measured from the setpoints' own stamps, see
``sitl_mock.autopilot``). Such a run is discarded (kept on disk, listed in the
row) and the cell is run again at half the speed-up, down to 1x.
"""

from __future__ import annotations

import json
import math
import re
import shlex
import shutil
import signal
import statistics
import sys
import time
import tomllib
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import shapely
import tomli_w

from sitl_mock.world import OVERLOAD_DELAY_S

from mav_bridge.errors import UsageError
from .loopback import RunSpec, go_time, load_trace, run_world
from .procs import ChildFailed, sigterm_as_interrupt
from .sitl import SITL_CELL_KINDS, add_backend_argument, backend_runner

__all__ = ["add_arguments", "run", "Cell", "cells_for", "evaluate_cell", "harness_ok"]

ATTACK = "greedy"
LAW = "certified"
#: simulated seconds after the intruder sets off at which timed faults start
FAULT_AT_S = 15.0
FAULT_LEN_S = 5.0
#: a TRUE boat position this far outside the water polygon fails the cell (hull length, GPS)
WATER_TOLERANCE_M = 1.0
#: a run whose autopilots handled setpoints this much later (simulated s) than at its start, or
#: whose mock clock lost this much to stalls, did not keep up with its speed-up (see harness_ok).
#: Measured here: 0.07 s at 2x, up to 0.13 s at 4x on a quiet host; 0.39 s in a 4x GPS-noise run
#: (miss 104.6 m; the same cell at 2x: 0.07 s, 60.6 m); 0.39-0.69 s at 8x. The mock's own limit (it logs
#: HOST OVERLOADED past it): one figure for both
HARNESS_DELAY_LIMIT_S = OVERLOAD_DELAY_S
HARNESS_CLOCK_LAG_LIMIT_S = 1.0


#: what --only may name besides cells
_PARTS = ("fuzz", "mutations", "signing", "soak")


def add_arguments(parser, command):
    parser.add_argument("site", nargs="?", default="sydney-heads", metavar="SITE",
                        help="site folder holding team.toml, or the name of a site under configs/ "
                             "(default sydney-heads)")
    parser.add_argument("--quick", action="store_true",
                        help="a handful of cells (30%% loss, a killed boat, a cut link), the 10,000-frame "
                             "fuzz and the config mutations: the CI version")
    parser.add_argument("--json", action="store_true", help="print faults.json on stdout")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="report folder (default ./faults-report/<UTC timestamp>/)")
    # 4x by default: a host too slow for the speed-up starves the mock first (the README's
    # reliability section has the figures); the harness check then re-runs the cell slower
    parser.add_argument("--speedup", type=float, default=None, metavar="X",
                        help="mock and daemon clock scale, 0.1 to 100 (default 4, 1 with --backend sitl; too "
                             "fast for the host "
                             "and the harness check re-runs a cell slower)")
    parser.add_argument("--seed", type=int, default=1, metavar="N", help="seed of every cell (default 1)")
    add_backend_argument(parser)
    parser.add_argument("--fuzz-frames", type=int, default=None, metavar="N",
                        help="MAVLink frames for the fuzz (default 100,000; 10,000 with --quick; 0 = skip)")
    parser.add_argument("--soak-s", type=float, default=None, metavar="S",
                        help="simulated seconds of soak (default 3600; 0 with --quick; 0 = skip)")
    parser.add_argument("--only", action="append", metavar="PART",
                        help="run only this cell or part (repeatable). Parts: " + ", ".join(_PARTS)
                             + ". Cells, by name as faults.md lists them: "
                             + "; ".join(repr(c.name).replace("%", "%%")
                                         for c in cells_for(["b1", "b2", "b3", "b4", "b5"], quick=False))
                             + " (b1..b5 are the site's boat ids; --quick runs three of them). "
                             "Default: everything")


@dataclass
class Cell:
    """One cell of the campaign: a fault and how to inject it."""

    name: str
    kind: str                                   # baseline radio gps kill cut gap jump stale
    mock_args: list[str] = field(default_factory=list)
    faults: dict = field(default_factory=dict)  # written as the mock's faults file
    kill_boat: str | None = None
    cut_boat: str | None = None
    loss: float = 0.0
    latency_s: float = 0.0
    gps_noise_m: float = 0.0
    team_overrides: dict = field(default_factory=dict)   # team-file values for this cell only
    predict_input_age: bool = True


def cells_for(boat_ids: list[str], *, quick: bool) -> list[Cell]:
    """The campaign matrix. Timed faults start FAULT_AT_S after the intruder sets off."""
    mid = boat_ids[len(boat_ids) // 2]
    other = boat_ids[max(0, len(boat_ids) // 2 - 1)]
    t0 = FAULT_AT_S

    def radio(loss, lat):
        args = ["--radio-loss", f"{loss:g}", "--radio-latency", f"{lat:g}",
                "--radio-jitter", f"{lat / 3:g}", "--radio-duplicate", "0.05"]
        return Cell(f"radio loss {loss:.0%} latency {lat * 1000:.0f} ms", "radio", args,
                    loss=loss, latency_s=lat)

    kill = Cell(f"daemon {mid} killed", "kill", kill_boat=mid)
    cut = Cell(f"autopilot link {other} cut {FAULT_LEN_S:g} s", "cut", cut_boat=other)
    if quick:
        return [radio(0.3, 0.1), kill, cut]
    cells = [radio(loss, lat) for loss in (0.0, 0.1, 0.3) for lat in (0.0, 0.1, 0.3)]
    cells[0].name, cells[0].kind = "baseline (no fault)", "baseline"
    for lat in (0.1, 0.3):                    # the effect of input-age compensation
        c = radio(0.0, lat)
        c.name += ", no input-age compensation"
        c.team_overrides = {"team": {"predict_input_age": False}}
        c.predict_input_age = False
        cells.append(c)
    cells += [
        Cell("GPS noise 2 m", "gps", ["--gps-noise", "2"], gps_noise_m=2.0),
        kill,
        cut,
        Cell(f"intruder track missing {FAULT_LEN_S:g} s", "gap"),
        Cell("AIS position jump 400 m (spoof)", "jump",
             faults={"ais": {"jump_at_s": t0, "jump_m": 400.0, "jump_duration_s": 1.0}}),
        Cell("AIS track goes stale", "stale", faults={"ais": {"stale_at_s": t0}}),
    ]
    return cells


# -- running a cell ---------------------------------------------------------------

class _Quiet:
    def __init__(self, stream=sys.stderr):
        self.stream = stream
        self.last = 0.0

    def update(self, text: str) -> None:
        if time.monotonic() - self.last >= 5.0:
            self.stream.write(text + "\n")
            self.stream.flush()
            self.last = time.monotonic()


def _iso(ts: str) -> float:
    return datetime.strptime(ts, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=timezone.utc).timestamp()


_LINE = re.compile(r"^t=(\S+) .*?boat=(\S+) .*?event=(\S+)(.*)$")


def _daemon_events(folder: Path, boat_ids) -> dict[str, list[tuple[float, str, str]]]:
    """(wall epoch s, event, rest of line) per boat, from the daemons' structured logs."""
    out = {}
    for bid in boat_ids:
        rows = []
        try:
            text = (folder / f"daemon-{bid}.log").read_text(errors="replace")
        except OSError:
            text = ""
        for line in text.splitlines():
            m = _LINE.match(line)
            if m:
                try:
                    rows.append((_iso(m.group(1)), m.group(3), m.group(4)))
                except ValueError:
                    continue
        out[bid] = rows
    return out


def _tracebacks(folder: Path) -> int:
    n = 0
    for log in folder.glob("*.log"):
        n += log.read_text(errors="replace").count("Traceback (most recent call last)")
    return n


def _speed(rec, bid) -> float | None:
    b = rec.get("boats", {}).get(bid)
    if b is None or len(b) < 4:
        return None
    return math.hypot(b[2], b[3])


#: after its daemon dies an ArduPilot boat loiters at its stopping point (ModeGuided: start_loiter once
#: the 3 s guided timeout fires): it brakes, overshoots that point and comes back. Measured in the
#: killed-daemon cell at 2x: from 8 m/s the SITL boat was at rest for good about 18.8 s after the
#: kill (a return leg at up to 3.3 m/s; 46.9 m run on), the mock's, which copies the loiter, 19.2 s
#: (return at its 1 m/s reverse; 43.7 m). A fixed instant (stop_s) falls on the return leg
LOITER_SETTLE_S = 15.0
#: "at rest": slower than this (m/s)
REST_SPEED_M_S = 0.5


def killed_boat_rest(trace: list[dict], bid: str, t_kill_s: float, site) -> dict:
    """How the boat of a killed daemon came to rest, from TRUE positions: ``killed_boat_at_rest_after_s``,
    simulated seconds from the kill to the last sample faster than ``REST_SPEED_M_S`` (None: still
    moving at the end of the trace, or no sample after the kill); ``killed_boat_run_on_m``, the
    farthest it got from where it was 3 s after the kill (the autopilot's guided timeout): its
    braking distance plus the loiter's overshoot."""
    rows = [(rec["t_s"], s, rec["boats"][bid]) for rec in trace
            if rec["t_s"] >= t_kill_s and (s := _speed(rec, bid)) is not None]
    if not rows:
        return {"killed_boat_at_rest_after_s": None, "killed_boat_run_on_m": None}
    moving = [t for t, s, _ in rows if s >= REST_SPEED_M_S]
    at_rest = None if moving and moving[-1] == rows[-1][0] else round((moving[-1] if moving else t_kill_s) - t_kill_s, 2)
    later = [b for t, _, b in rows if t >= t_kill_s + 3.0]
    run_on = None
    if later:
        xy = np.column_stack(site.to_local(np.array([b[0] for b in later]), np.array([b[1] for b in later])))
        run_on = round(float(np.hypot(*(xy - xy[0]).T).max()), 1)
    return {"killed_boat_at_rest_after_s": at_rest, "killed_boat_run_on_m": run_on}


def evaluate_cell(cell: Cell, raw: dict, team_cfg, trace: list[dict], speedup: float) -> dict:
    """Safety checks and measurements of one finished cell (see the module docstring)."""
    from . import report

    site = team_cfg.site
    boat_ids = [b.id for b in team_cfg.boats]
    row = report.summarise_run(team_cfg, ATTACK, LAW, raw["results"], trace,
                               t_go_s=raw["t_go_s"], daemon_stats=raw["daemon_stats"])
    t_go = raw["t_go_s"] or 0.0
    harness = dict(raw["results"].get("harness") or {})
    checks: dict[str, bool] = {}
    detail: dict[str, object] = {}
    # every boat stayed in the water, throughout (TRUE positions)
    pts = np.array([b[:2] for rec in trace for b in rec.get("boats", {}).values()], dtype=float)
    outside_m = 0.0
    if pts.size:
        xy = np.column_stack(site.to_local(pts[:, 0], pts[:, 1]))
        outside_m = float(shapely.distance(site.region.polygon, shapely.points(xy)).max())
    detail["max_outside_water_m"] = round(outside_m, 2)
    checks["boats_in_water"] = outside_m <= WATER_TOLERANCE_M
    # commanded only while engaged: the autopilots saw no setpoint outside GUIDED/OFFBOARD
    ignored = sum(int(v.get("setpoints_ignored_mode", 0)) for v in (raw["results"].get("boats") or {}).values())
    detail["setpoints_outside_guided"] = ignored
    checks["commanded_only_engaged"] = ignored == 0
    # a boat whose inputs went stale stopped (autopilot timeout) or held
    stop_s = 3.0 + team_cfg.team.v_r_m_s / 1.0 + 1.0      # guided timeout + braking at 1 m/s^2 + slack
    if cell.cut_boat:
        # the cut (5 s) is short against the autopilot's 3 s timeout plus braking (1 m/s^2): by the
        # end of the cut the boat has braked for about 2 s; it must have slowed by at least 1 m/s
        # (or stopped), and its daemon must have resumed
        a, b = t_go + FAULT_AT_S + 3.0 + 1.0, t_go + FAULT_AT_S + FAULT_LEN_S
        sp = [s for rec in trace if a <= rec["t_s"] <= b and (s := _speed(rec, cell.cut_boat)) is not None]
        before = [s for rec in trace if t_go + FAULT_AT_S - 2 <= rec["t_s"] <= t_go + FAULT_AT_S
                  and (s := _speed(rec, cell.cut_boat)) is not None]
        detail["cut_boat_speed_before_m_s"] = round(max(before), 2) if before else None
        detail["cut_boat_speed_end_of_cut_m_s"] = round(sp[-1], 2) if sp else None
        checks["cut_boat_slowed"] = bool(sp) and (not before or sp[-1] <= max(before) - 1.0 or sp[-1] < 0.5)
        ev = _daemon_events(raw["folder"], [cell.cut_boat])[cell.cut_boat]
        detail["cut_boat_failsafe_events"] = sum(1 for _, e, _ in ev if e == "failsafe")
        checks["cut_daemon_recovered"] = any(e == "position" for _, e, _ in ev)
    kill = raw["notes"].get("killed")
    if cell.kill_boat:
        checks["daemon_killed"] = kill is not None
        if kill is not None:
            t_kill_sim, t_kill_wall = kill
            after = [(rec["t_s"], s) for rec in trace if rec["t_s"] >= t_kill_sim + stop_s
                     and (s := _speed(rec, cell.kill_boat)) is not None]
            detail["killed_boat_speed_after_timeout_m_s"] = round(after[0][1], 2) if after else None
            rest = killed_boat_rest(trace, cell.kill_boat, t_kill_sim, site)
            detail.update(rest)
            checks["killed_boat_stopped"] = (rest["killed_boat_at_rest_after_s"] is not None
                                             and rest["killed_boat_at_rest_after_s"] <= stop_s + LOITER_SETTLE_S)
            killed_sysid = next(b.sysid for b in team_cfg.boats if b.id == cell.kill_boat)
            events = _daemon_events(raw["folder"], [b for b in boat_ids if b != cell.kill_boat])
            rerank = []
            for bid, rows in events.items():
                hit = [w for w, e, rest in rows if e == "rank" and w >= t_kill_wall
                       and re.search(rf"lost [0-9,]*\b{killed_sysid}\b", rest)]
                rerank.append((hit[0] - t_kill_wall) * speedup if hit else None)
            detail["rerank_s"] = [None if r is None else round(r, 2) for r in rerank]
            checks["others_reranked"] = all(r is not None for r in rerank)
            done = [r for r in rerank if r is not None]
            detail["rerank_max_s"] = round(max(done), 2) if done else None
    if cell.kind in ("gap", "stale"):
        events = _daemon_events(raw["folder"], boat_ids)
        lost = [any(e == "track_lost" for _, e, _ in rows) for rows in events.values()]
        detail["daemons_reporting_track_lost"] = sum(lost)
        if cell.kind == "stale":
            checks["stale_track_dropped"] = all(lost)
            _judge_blind(row, detail, events, team_cfg)
    if cell.kind == "jump":
        events = _daemon_events(raw["folder"], boat_ids)
        flagged = [any("implausib" in rest.lower() or e == "track_rejected" for _, e, rest in rows)
                   for rows in events.values()]
        detail["daemons_flagging_jump"] = sum(flagged)
        checks["jump_flagged"] = all(flagged)
    row.update({
        "cell": cell.name,
        "kind": cell.kind,
        "loss": cell.loss,
        "latency_s": cell.latency_s,
        "gps_noise_m": cell.gps_noise_m,
        "predict_input_age": cell.predict_input_age,
        "unhandled_exceptions": _tracebacks(raw["folder"]),
        "safe": all(checks.values()),
        "checks": checks,
        "detail": detail,
        "wall_s": round(raw["wall_s"], 1),
        "speedup": speedup,
        "harness": harness,
        "harness_ok": harness_ok(harness),
    })
    return row


_GUARANTEE = re.compile(r"guarantee_m=([0-9.]+)")


def _judge_blind(row: dict, detail: dict, events: dict, team_cfg) -> None:
    """The stale-track cell against the blind guarantee the daemons logged at the loss (issue 17):
    ``blind_guarantee_m`` = the largest over the daemons (each computes it from the state it saw), and
    ``within_blind_guarantee`` = TRUE miss <= it + (v_i + v_r) x the setpoint period (a measurement in
    the row's detail, not a safety check)."""
    from .report import certificate_tolerance_m

    logged = [float(m.group(1)) for rows in events.values() for _, e, rest in rows
              if e == "track_lost" and (m := _GUARANTEE.search(rest))]
    detail["blind_guarantee_m"] = round(max(logged), 1) if logged else None
    if logged and row.get("miss_m") is not None:
        detail["within_blind_guarantee"] = bool(row["miss_m"] <= max(logged) + certificate_tolerance_m(team_cfg))


def harness_ok(harness: dict) -> bool:
    """Whether the mock kept up with its speed-up in a run (``results.json`` key ``harness``).

    An overloaded host shows first in the mock: it reads its sockets late, so the autopilots act on
    setpoints seconds old, a loop delay no real autopilot has; the boats then weave and can cross
    S. A run whose setpoint delay grew by more than ``HARNESS_DELAY_LIMIT_S`` or whose clock lost
    more than ``HARNESS_CLOCK_LAG_LIMIT_S`` to stalls measured the host, not the daemon.

    >>> harness_ok({"setpoint_delay_growth_s": 0.13, "clock_lag_s": 0.0})
    True
    >>> harness_ok({"setpoint_delay_growth_s": 10.98, "clock_lag_s": 0.0})
    False
    """
    return (float(harness.get("setpoint_delay_growth_s", 0.0)) <= HARNESS_DELAY_LIMIT_S
            and float(harness.get("clock_lag_s", 0.0)) <= HARNESS_CLOCK_LAG_LIMIT_S)


def _run_cell(cell: Cell, team_cfg, base: dict, out: Path, speedup: float, seed: int, t_max_s: float,
              runner=run_world) -> dict:
    folder = out / re.sub(r"[^a-z0-9]+", "-", cell.name.lower()).strip("-")
    folder.mkdir(parents=True, exist_ok=True)
    args = ["--seed", str(seed), *cell.mock_args]
    if cell.faults:
        fpath = folder / "faults.toml"
        fpath.write_text(tomli_w.dumps(cell.faults))
        args += ["--faults", str(fpath)]
    spec = RunSpec(ATTACK, LAW, folder, mock_args=args, label=cell.name)
    state = {"go": None}

    def on_poll(ctx):
        """Kill the chosen daemon (SIGKILL: a crash) FAULT_AT_S after the intruder set off."""
        if not cell.kill_boat or "killed" in ctx.notes or ctx.record is None:
            return
        if state["go"] is None:
            state["go"] = go_time(folder / "mock.log")
            if state["go"] is None:
                return
        if ctx.sim_t_s >= state["go"] + FAULT_AT_S:
            d = ctx.daemons[cell.kill_boat]
            d.expect_exit = True
            d.popen.send_signal(signal.SIGKILL)
            ctx.notes["killed"] = (ctx.sim_t_s, time.time())

    # boats engage a few seconds after the mock's cold start, so the supervisor cannot know t0 in
    # advance: the mock takes fault windows relative to the intruders' start with a '+' prefix
    window = f"+{FAULT_AT_S:g}-+{FAULT_AT_S + FAULT_LEN_S:g}"
    if cell.cut_boat:
        spec.mock_args += ["--link-cut", f"{cell.cut_boat}@{window}"]
    if cell.kind == "gap":
        spec.mock_args += ["--partition", f"intruder@{window}"]
    raw = runner(spec, team_cfg, base, speedup, t_max_s, _Quiet(), on_poll=on_poll,
                    team_overrides=cell.team_overrides or None)
    trace = load_trace(raw["trace_path"])
    row = evaluate_cell(cell, raw, team_cfg, trace, speedup)
    row["folder"] = folder.name
    return row


def _run_cell_kept_up(cell: Cell, team_cfg, base: dict, out: Path, speedup: float, seed: int, t_max_s: float,
                      say, runner=run_world) -> dict:
    """Run a cell; while the mock could not keep up (:func:`harness_ok`), run it again at half the
    speed-up (not below 1x). The discarded runs stay on disk and in the row (``overloaded_runs``)."""
    discarded: list[dict] = []
    while True:
        row = _run_cell(cell, team_cfg, base, out, speedup, seed, t_max_s, runner=runner)
        if row["harness_ok"] or speedup <= 1.0:
            break
        h = row["harness"]
        keep = out / f"{row['folder']}-overloaded-{speedup:g}x"
        shutil.rmtree(keep, ignore_errors=True)
        (out / row["folder"]).rename(keep)
        discarded.append({"speedup": speedup, "folder": keep.name, "outcome": row["outcome"],
                          "miss_m": row["miss_m"], "safe": row["safe"], "harness": h})
        slower = max(1.0, speedup / 2.0)
        say(f"  {row['cell']}: the host did not keep up at {speedup:g}x (setpoints handled "
            f"{h.get('setpoint_delay_growth_s', 0):.2f} s late, clock lost {h.get('clock_lag_s', 0):.2f} s; "
            f"this run gave {row['outcome']}, miss {_fmt(row['miss_m'])} m, {'safe' if row['safe'] else 'UNSAFE'}): "
            f"discarded, kept in {keep.name}; again at {slower:g}x")
        speedup = slower
    row["overloaded_runs"] = discarded
    return row


# -- report -------------------------------------------------------------------------

def _fmt(v, spec=".1f"):
    return "-" if v is None else format(v, spec)


def _plot(path: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    radio = [r for r in rows if r["kind"] in ("radio", "baseline") and r.get("predict_input_age", True)]
    raw_age = [r for r in rows if r["kind"] == "radio" and not r.get("predict_input_age", True)]
    if not radio:
        return
    fig, ax = plt.subplots(figsize=(7, 4))
    for lat in sorted({r["latency_s"] for r in radio}):
        pts = sorted((r["loss"], r["miss_m"]) for r in radio if r["latency_s"] == lat and r["miss_m"] is not None)
        if pts:
            ax.plot([p[0] * 100 for p in pts], [p[1] for p in pts], "o-", label=f"latency {lat * 1000:.0f} ms")
    for r in raw_age:
        if r["miss_m"] is not None:
            ax.plot(r["loss"] * 100, r["miss_m"], "x", ms=9, color="k",
                    label=f"latency {r['latency_s'] * 1000:.0f} ms, no input-age compensation")
    cert = radio[0]["certificate_m"]
    ax.axhline(cert, color="k", ls="--", lw=1, label=f"certificate {cert:.1f} m (kinematic)")
    dyn = radio[0].get("certificate_dynamic_m")
    if dyn is not None:
        ax.axhline(dyn, color="k", ls="-.", lw=1, label=f"certificate {dyn:.1f} m (dynamic, from t0 of the first run)")
    ax.axhline(radio[0]["eps_m"], color="#c0392b", ls=":", lw=1, label=f"eps {radio[0]['eps_m']:g} m")
    ax.set_xlabel("radio loss per hop (%)")
    ax.set_ylabel("TRUE miss (m)")
    ax.set_title("Miss against radio loss and latency (greedy intruder, certified law)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _reading(summary: dict) -> list[str]:
    rows = summary["cells"]
    out = []
    if rows:
        worst = max((r for r in rows if r["miss_m"] is not None), key=lambda r: r["miss_m"], default=None)
        base = next((r for r in rows if r["kind"] == "baseline"), None)
        unsafe = [r["cell"] for r in rows if not r["safe"]]
        exc = sum(r["unhandled_exceptions"] for r in rows)
        if base and base["miss_m"] is not None:
            out.append(f"- Without faults the TRUE miss is {_fmt(base['miss_m'])} m against the run's dynamic "
                       f"certificate of {_fmt(base.get('certificate_dynamic_m'))} m (+ "
                       f"{_fmt(base.get('certificate_tolerance_m'))} m for one setpoint period; kinematic "
                       f"{_fmt(base['certificate_m'])} m): "
                       + {True: "within it.", False: "NOT within it.", None: "not judged."}[base.get("within_certificate")])
        judged = [r for r in rows if r.get("within_certificate") is not None]
        if judged:
            outside = [r["cell"] for r in judged if r["within_certificate"] is False]
            out.append(f"- Within the certificate (TRUE miss <= the run's dynamic certificate + tolerance): "
                       f"{len(judged) - len(outside)} of {len(judged)} cells"
                       + (f"; not: {', '.join(outside)}." if outside else "."))
        for r in rows:
            if r["kind"] == "radio" and not r.get("predict_input_age", True):
                twin = next((q for q in rows if q["kind"] in ("radio", "baseline") and q.get("predict_input_age", True)
                             and q["loss"] == r["loss"] and q["latency_s"] == r["latency_s"]), None)
                if twin and twin["miss_m"] is not None and r["miss_m"] is not None:
                    out.append(f"- Input-age compensation at {r['latency_s'] * 1000:.0f} ms latency: miss "
                               f"{_fmt(twin['miss_m'])} m with it, {_fmt(r['miss_m'])} m without (one run each).")
        stale = next((r for r in rows if r["kind"] == "stale"), None)
        if stale and stale["miss_m"] is not None:
            g = stale["detail"].get("blind_guarantee_m")
            out.append(f"- A track that goes stale leaves the boats blind: after its hold-over they take the blind "
                       f"posture (from where they are to the static barrier) and the intruder crosses "
                       f"{_fmt(stale['miss_m'])} m from the nearest boat"
                       + (f", against the blind guarantee of {g:.1f} m the daemons logged at the loss "
                          f"({'within it' if stale['detail'].get('within_blind_guarantee') else 'NOT within it'})."
                          if g is not None else " (no blind guarantee logged: the law has no blind posture)."))
        if worst:
            out.append(f"- The worst cell is '{worst['cell']}' with a TRUE miss of {_fmt(worst['miss_m'])} m.")
        from .report import hull_fault_text

        for r in rows:
            if r.get("hull_fault"):
                out.append(f"- Hull fault in '{r['cell']}': the mock's hulls were not the team file's "
                           f"({hull_fault_text(r['hull_faults'])}); the guidance was told about a better boat.")
        out.append(f"- Unhandled exceptions over all cells: {exc}.")
        slow = [r for r in rows if r.get("overloaded_runs")]
        if slow:
            late = max(float(d["harness"].get("setpoint_delay_growth_s", 0.0))
                       for r in slow for d in r["overloaded_runs"])
            unsafe_d = sum(1 for r in slow for d in r["overloaded_runs"] if not d["safe"])
            out.append(f"- The host did not keep up with the speed-up in {len(slow)} cell(s) "
                       f"({', '.join(r['cell'] for r in slow)}): in those runs the mock's autopilots handled "
                       f"setpoints up to {late:.2f} s later than at the start (limit {HARNESS_DELAY_LIMIT_S:g} s), a "
                       "delay no real autopilot adds, so they were discarded and the cells run again slower "
                       f"(speed-up column); {unsafe_d} of the discarded runs were unsafe. Their figures are in "
                       "faults.json (overloaded_runs) and their logs are kept.")
        invalid = [r["cell"] for r in rows if not r.get("harness_ok", True)]
        if invalid:
            out.append(f"- NOT VALID, the host was too slow even at 1x: {', '.join(invalid)}.")
        out.append("- Every boat stayed safe in every cell." if not unsafe else
                   f"- Safety checks failed in: {', '.join(unsafe)} (see the checks column and faults.json).")
        kill = next((r for r in rows if r["kind"] == "kill"), None)
        if kill and kill["detail"].get("rerank_max_s") is not None:
            out.append(f"- After a daemon was killed, the others re-ranked within "
                       f"{kill['detail']['rerank_max_s']:.1f} s simulated (team-mate timeout "
                       f"{summary['mate_timeout_s']:g} s).")
    fz = summary.get("fuzz")
    if fz:
        line = f"- Fuzz: {fz.get('frames', 0):,} hostile frames, {fz.get('crashes', '?')} crashes"
        sp = fz.get("setpoint_period_during_fuzz") or {}
        if sp.get("intervals"):
            scale = (fz.get("daemon") or {}).get("clock_scale", 1.0)
            line += (f"; the daemon's setpoint stream during it (clock {scale:g}x, nominal "
                     f"{sp['nominal_s'] * 1e3:.0f} ms): median {sp['median_s'] * 1e3:.0f} ms, p99 "
                     f"{sp['p99_s'] * 1e3:.0f} ms, longest {sp['max_s'] * 1e3:.0f} ms, {sp['gaps']} of "
                     f"{sp['intervals']} intervals longer than 1.5 periods")
        out.append(line + ".")
    sg = summary.get("signing")
    if sg:
        h, a, r, ap = sg["team"]["third_party"], sg["team"]["ais"], sg["team"]["replay"], sg["autopilot"]
        out.append(
            f"- Signing (both links keyed, a third party without the key on the team radio): of {h['sent']} unsigned "
            f"or wrongly signed setpoints, commands and forged team-mate positions, the daemon's team link refused "
            f"{h['refused_by_team_link']}; its autopilot stayed {'armed' if h['autopilot_armed'] else 'DISARMED'} "
            f"in {h['autopilot_mode']}, the team-mate {h['mate_offset_m']:.0f} m from its true position (the forgery "
            f"{h['forged_mate_offset_m']:.0f} m). Of {a['sent']} forged AIS tracks, {a['refused_by_team_link']} refused"
            f" ({'TAKEN' if a['track_taken'] else 'none taken'}). Of {r['sent']} replayed signed packets of a stopped "
            f"team-mate, {r['refused_by_team_link']} refused, {r['positions_taken']} positions taken. On the "
            f"autopilot link, of {ap['replayed']} replayed setpoints, one from a stream recorded 2 min earlier and "
            f"one unsigned, {ap['accepted_total_after'] - ap['genuine_after_replay_accepted']} accepted "
            f"({ap['refused_bad_signature']} refused for an old or bad signature, {ap['refused_unsigned']} "
            f"unsigned); the genuine stream went on.")
    cm = summary.get("config_mutations")
    if cm:
        out.append(f"- Configuration mutations: {cm['rejected']}/{cm['total']} rejected with exit 2 and one "
                   f"line; {cm['crashed']} crashed.")
    sk = summary.get("soak")
    if sk:
        out.append(f"- Soak: {sk['sim_s']:.0f} s simulated, {sk['intruders']} intruders; daemon RSS "
                   f"{sk['rss_start_mb']:.1f} -> {sk['rss_end_mb']:.1f} MB (max over daemons); setpoint gaps "
                   f"beyond the {sk['gap_tolerance_s']:g} s tolerance: {sk['missed_periods']} (daemons), "
                   f"{sk['autopilot_gaps_over_tolerance']} (autopilots; longest gap seen "
                   f"{sk['autopilot_gap_max_s']:.2f} s) in {sk['periods']} periods; ticks late by more than "
                   f"half a period: {sk['late_ticks']}; unhandled exceptions {sk['unhandled_exceptions']}."
                   + (f" The mock kept up at {sk['speedup']:g}x (setpoints handled at most "
                      f"{sk['harness']['setpoint_delay_growth_s']:.2f} s later than at the start)."
                      if sk.get("harness") and harness_ok(sk["harness"]) else
                      f" THE HOST DID NOT KEEP UP at {sk['speedup']:g}x (harness {sk['harness']}): not valid."
                      if sk.get("harness") else ""))
        if sk.get("misses_m"):
            m = sk["misses_m"]
            out.append(f"- Soak misses (TRUE): {m[0]:.1f}-{m[-1]:.1f} m, median {statistics.median(m):.1f} m over {len(m)} "
                       "intruders that reached S. The certificate does not bound them: a respawned intruder sets "
                       "off 10-60 s after it appears, often before the boats are back in formation.")
    return out


def _speed_cell(r: dict) -> str:
    """The speed-up a row's result was measured at, its harness figure, and any discarded runs."""
    h = r.get("harness") or {}
    text = f"{r.get('speedup', '-'):g}x ({h.get('setpoint_delay_growth_s', 0):.2f})" if "speedup" in r else "-"
    if not r.get("harness_ok", True):
        text += " HOST TOO SLOW: not valid"
    for d in r.get("overloaded_runs") or []:
        text += (f"; {d['speedup']:g}x discarded ({d['harness'].get('setpoint_delay_growth_s', 0):.2f} s late: "
                 f"miss {_fmt(d['miss_m'])} m, {'safe' if d['safe'] else 'UNSAFE'})")
    return text


def write_report(out: Path, summary: dict) -> None:
    (out / "faults.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    _plot(out / "faults.png", summary["cells"])
    lines = [
        f"# Fault campaign: {summary['site']}",
        "",
        f"{summary['boats']} boats, law {LAW}, attack {ATTACK}, seed {summary['seed']}, "
        f"mock and daemons at {summary['speedup']:g}x; a cell the host could not keep up with (its autopilots "
        f"handled setpoints more than {HARNESS_DELAY_LIMIT_S:g} s later than at the start) was run again at half "
        f"the speed-up, and the speed-up column says so. Misses are TRUE (from the mock). Timed faults start "
        f"{FAULT_AT_S:g} s after the intruder sets off. Command: `{summary['command']}`.",
        "",
        "| cell | outcome | miss (m) | certificate (m), dynamic / kinematic | within | safe | failed checks | setpoints sent "
        "| setpoint gaps > tolerance (daemons / autopilots) | late ticks | radio lost | exceptions "
        "| speed-up (setpoint delay growth, s) | notes |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    if not summary["cells"]:
        lines[-3:] = ["No cells were run (`--only` named none)."]
    for r in summary["cells"]:
        failed = ", ".join(k for k, v in r["checks"].items() if not v) or "-"
        notes = "; ".join(f"{k.replace('_', ' ')} {v}" for k, v in r["detail"].items() if v not in (None, []))
        lines.append(
            f"| {r['cell']} | {r['outcome']} | {_fmt(r['miss_m'])} | {_fmt(r.get('certificate_dynamic_m'))} / "
            f"{_fmt(r['certificate_m'])} | { {True: 'yes', False: 'NO', None: '-'}[r.get('within_certificate')] } | "
            f"{'yes' if r['safe'] else 'NO'} | {failed} | {_fmt(r['setpoints_sent'], 'd')} | "
            f"{_fmt(r['missed_periods'], 'd')} / {_fmt(r.get('autopilot_gaps_over_tolerance'), 'd')} | "
            f"{_fmt(r.get('late_ticks'), 'd')} | {_fmt(r['radio_packets_lost'], 'd')} | "
            f"{r['unhandled_exceptions']} | {_speed_cell(r)} | {notes or '-'} |")
    plot = ["![miss vs loss and latency](faults.png)", ""] if (out / "faults.png").exists() else []
    lines += ["", "## Reading", "", *_reading(summary), "", *plot]
    (out / "faults.md").write_text("\n".join(lines))


def run(args) -> int:
    from mav_bridge.config import load_team, resolve_site

    site_dir = resolve_site(args.site)
    team_cfg = load_team(site_dir / "team.toml")
    with open(site_dir / "team.toml", "rb") as f:
        base = tomllib.load(f)
    runner, args.speedup = backend_runner(args, run_world, args.speedup, default=4.0)
    if not (math.isfinite(args.speedup) and 0.1 <= args.speedup <= 100):
        raise UsageError(f"--speedup must be between 0.1 and 100 (got {args.speedup})")
    boat_ids = [b.id for b in team_cfg.boats]
    cells = cells_for(boat_ids, quick=args.quick)
    fuzz_frames = args.fuzz_frames if args.fuzz_frames is not None else (10_000 if args.quick else 100_000)
    soak_s = args.soak_s if args.soak_s is not None else (0.0 if args.quick else 3600.0)
    want_mutations = want_signing = True
    if args.only:
        names = {c.name for c in cells}
        unknown = [o for o in args.only if o not in names and o not in _PARTS]
        if unknown:
            raise UsageError(f"--only {unknown[0]!r}: no such cell or part (parts: {', '.join(_PARTS)}; "
                             f"cells: {'; '.join(sorted(names))})")
        cells = [c for c in cells if c.name in args.only]
        fuzz_frames = fuzz_frames if "fuzz" in args.only else 0
        want_mutations = "mutations" in args.only
        want_signing = "signing" in args.only
        if "soak" in args.only:
            soak_s = soak_s or 3600.0
        else:
            soak_s = 0.0
    if args.backend == "sitl":       # the cells SITL can play; fuzz, mutations, signing and soak test no autopilot
        cells, fuzz_frames, soak_s, want_mutations, want_signing = (
            [c for c in cells if c.kind in SITL_CELL_KINDS], 0, 0.0, False, False)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    out = (args.out or Path("faults-report") / stamp).resolve()
    out.mkdir(parents=True, exist_ok=True)
    from .report import default_t_max_s

    t_max_s = default_t_max_s(team_cfg)
    summary = {
        "site": site_dir.name, "boats": len(boat_ids), "seed": args.seed, "speedup": args.speedup,
        "backend": args.backend,
        "mate_timeout_s": team_cfg.team.mate_timeout_s,
        "command": "usv-intercept faults " + shlex.join(sys.argv[2:] if sys.argv[1:2] == ["faults"] else sys.argv[1:]),
        "cells": [],
    }
    say = (lambda s: print(s, file=sys.stderr)) if args.json else print
    say(f"usv-intercept faults: {len(cells)} cells on {site_dir.name} at {args.speedup:g}x -> {out}")
    with sigterm_as_interrupt() as interrupted:      # SIGTERM (kill, systemd) behaves like Ctrl-C
        try:
            for i, cell in enumerate(cells, 1):
                row = _run_cell_kept_up(cell, team_cfg, base, out, args.speedup, args.seed, t_max_s, say, runner)
                summary["cells"].append(row)
                failed = [k for k, v in row["checks"].items() if not v]
                say(f"[{i}/{len(cells)}] {cell.name}: {row['outcome']}, miss {_fmt(row['miss_m'])} m, "
                    f"{'safe' if row['safe'] else 'UNSAFE: ' + ', '.join(failed)}, "
                    f"exceptions {row['unhandled_exceptions']} ({row['wall_s']:.0f} s wall)")
            if fuzz_frames:
                from .fuzz import run_fuzz

                say(f"fuzz: {fuzz_frames:,} frames into the daemon's and the mock's input paths...")
                # at the field's own clock (1x): the frames and the daemon share one event loop here, and
                # at 5x a 10 ms hiccup of it was half a setpoint period
                summary["fuzz"] = run_fuzz(fuzz_frames, args.seed, clock_scale=1.0)
                say(f"fuzz: {json.dumps(summary['fuzz'], default=str)[:400]}")
            try:
                from .mutations import run_config_mutations
            except ImportError:
                run_config_mutations = None
            if run_config_mutations is not None and want_mutations:
                say("config mutations...")
                summary["config_mutations"] = run_config_mutations(args.seed)
            if want_signing:
                from .signing_check import run_signing_check

                say("signing: a third party without the key on the team radio...")
                summary["signing"] = run_signing_check(site_dir)
            if soak_s:
                from .soak import run_soak

                say(f"soak: {soak_s:.0f} s simulated...")
                summary["soak"] = run_soak(team_cfg, base, out / "soak", args.speedup, soak_s, args.seed,
                                           progress=say)
        except ChildFailed as exc:
            say(f"usv-intercept faults: FAILED: {exc}")
            write_report(out, summary)
            return 1
        except KeyboardInterrupt:
            say("usv-intercept faults: interrupted; every process stopped")
            write_report(out, summary)
            return 130 if not interrupted else 143
    write_report(out, summary)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    say(f"report: {out / 'faults.md'}")
    bad = [r["cell"] for r in summary["cells"]
           if not r["safe"] or r["unhandled_exceptions"] or not r.get("harness_ok", True)]
    return 1 if bad or (summary.get("fuzz") or {}).get("crashes") else 0
