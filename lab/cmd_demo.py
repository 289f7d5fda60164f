"""`usv-intercept demo`: a whole team over real MAVLink on loopback, and a report.

For every attack and law it starts the mock world (one process: every boat's
autopilot, the radio hub, the intruder actor) and one daemon process per boat,
exactly as a user would by hand, on free loopback ports, with ``engage =
"auto"``. It shows one live status line, waits for the intruder's outcome
(judged by the mock from TRUE boat positions), stops everything, and writes
summary.json, summary.md, map.png, timeline.png and the per-boat .tlog files.
"""

from __future__ import annotations

import math
import sys
import time
import tomllib
from datetime import datetime, timezone
from pathlib import Path

from mav_bridge.errors import UsageError
from .loopback import RunSpec, load_trace, run_world
from .procs import ChildFailed, sigterm_as_interrupt

__all__ = ["add_arguments", "run", "DEFAULT_SITE"]

DEFAULT_SITE = "sydney-heads"
DEFAULT_ATTACKS = ("greedy", "slide")
LAWS = ("certified", "paper")


def add_arguments(parser, command):
    parser.add_argument("site", nargs="?", default=DEFAULT_SITE,
                        help=f"site folder (or a name under configs/); default {DEFAULT_SITE}")
    parser.add_argument("--attacker", action="append", dest="attackers", metavar="A",
                        help="attack to run (repeatable); default: greedy, slide, and waypoints "
                             "if the site defines them")
    parser.add_argument("--law", choices=LAWS, default="certified",
                        help="law under test (default certified); the other law runs too for comparison")
    parser.add_argument("--only", action="store_true", help="run only --law, without the comparison law")
    parser.add_argument("--speedup", type=float, default=None,
                        help="simulated seconds per wall second for the mock and the daemons "
                             "(default: the site's [mock] speedup, else 4; at 8x five boats saturate 2 cores)")
    parser.add_argument("--out", type=Path, default=None,
                        help="report folder (default ./demo-report/<UTC timestamp>/)")
    parser.add_argument("--t-max", type=float, default=None, dest="t_max_s",
                        help="simulated seconds before an undecided intrusion counts as timeout")


class _Status:
    """One live status line on a terminal; plain lines (every few seconds) otherwise."""

    def __init__(self, stream=sys.stdout):
        self.stream = stream
        self.tty = stream.isatty()
        self.last_plain = 0.0
        self.width = 0

    def update(self, text: str) -> None:
        if self.tty:
            pad = max(0, self.width - len(text))
            self.stream.write("\r" + text + " " * pad)
            self.width = len(text)
            self.stream.flush()
        elif time.monotonic() - self.last_plain >= 3.0:
            self.stream.write(text + "\n")
            self.stream.flush()
            self.last_plain = time.monotonic()

    def line(self, text: str) -> None:
        if self.tty and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.width = 0
        self.stream.write(text + "\n")
        self.stream.flush()


def run(args) -> int:
    from . import report
    from mav_bridge.config import load_team, resolve_site
    from sitl_mock.teamfile import load_mock

    site_dir = resolve_site(args.site)
    base_path = site_dir / "team.toml"
    team_cfg = load_team(base_path)              # every config error surfaces before anything starts
    with open(base_path, "rb") as f:
        base = tomllib.load(f)
    mock_cfg = load_mock(team_cfg)
    speedup = args.speedup if args.speedup is not None else (
        mock_cfg.speedup if mock_cfg.speedup and mock_cfg.speedup != 1.0 else 4.0)
    if not (math.isfinite(speedup) and 0.1 <= speedup <= 100):
        raise UsageError(f"--speedup must be between 0.1 and 100 (got {speedup})")
    attacks = args.attackers or list(DEFAULT_ATTACKS) + (
        ["waypoints"] if getattr(mock_cfg, "waypoints", None) else [])
    laws = [args.law] + ([] if args.only else [l for l in LAWS if l != args.law])
    t_max_s = args.t_max_s or report.default_t_max_s(team_cfg)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    out = (args.out or Path("demo-report") / stamp).resolve()
    out.mkdir(parents=True, exist_ok=True)

    status = _Status()
    status.line(f"usv-intercept demo: site {site_dir.name}, {len(team_cfg.boats)} boats, "
                f"attacks {', '.join(attacks)}, laws {', '.join(laws)}, speedup {speedup:g}x -> {out}")
    runs = []
    t0 = time.monotonic()
    with sigterm_as_interrupt() as interrupted:      # SIGTERM behaves like Ctrl-C
        try:
            for attack in attacks:
                for law in laws:
                    spec = RunSpec(attack, law, out / f"{attack}-{law}")
                    raw = run_world(spec, team_cfg, base, speedup, t_max_s, status)
                    trace = load_trace(raw["trace_path"])
                    row = report.summarise_run(team_cfg, spec.attack, spec.law, raw["results"], trace,
                                               t_go_s=raw["t_go_s"], daemon_stats=raw["daemon_stats"])
                    row["wall_s"] = round(raw["wall_s"], 2)
                    row["folder"] = str(spec.folder.relative_to(out))
                    runs.append((row, trace))
                    status.line(report.one_line(row))
        except ChildFailed as exc:
            status.line(f"usv-intercept demo: FAILED: {exc}")
            return 1
        except KeyboardInterrupt:
            status.line("usv-intercept demo: interrupted; every process stopped")
            return 130 if not interrupted else 143
    summary = report.write_report(out, team_cfg, site_dir, speedup, time.monotonic() - t0, runs)
    status.line(f"report: {out / 'summary.md'} ({len(summary['runs'])} runs, "
                f"{summary['wall_s']:.1f} s wall at {speedup:g}x)")
    return 0
