"""`usv-intercept demo`: a whole team over real MAVLink on loopback, and a report.

For every attack and law it starts the mock world (one process: every boat's
autopilot, the radio hub, the intruder actor) and one daemon process per boat,
exactly as a user would by hand, on free loopback ports, with ``engage =
"auto"``. It shows one live status line, waits for the intruder's outcome
(judged by the mock from TRUE boat positions), stops everything, and writes
summary.json, summary.md, map.png, timeline.png and the per-boat .tlog files.

Every argument is checked before anything starts (no folder, no process): a bad
one is one line with exit code 2. The comparison law runs only where the site's
team file accepts it (the paper law is refused on a non-convex R unless
``team.allow_nonconvex``); a refused comparison is skipped with one line saying why.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
from datetime import datetime, timezone
from pathlib import Path

from guidance.attackers import ATTACKERS
from mav_bridge.errors import UsageError
from .loopback import RunSpec, load_trace, run_world
from .procs import ChildFailed, sigterm_as_interrupt
from .sitl import add_backend_argument, backend_note, backend_runner

__all__ = ["add_arguments", "run", "DEFAULT_SITE", "ATTACKS", "LAWS", "law_refusal", "plan_laws"]

DEFAULT_SITE = "sydney-heads"
DEFAULT_ATTACKS = ("greedy", "slide")
LAWS = ("certified", "paper")
#: every single-intruder policy that needs no parameters (``waypoints`` needs a path the demo cannot give)
ATTACKS = tuple(a for a in ATTACKERS if a != "waypoints")

STATUS_KEY = """\
while a run goes, one status line (on a terminal it is redrawn in place):
  [greedy/certified] wall  12.3s sim   48.2s  b1:GUIDED* b2:HOLD ...  intruder to S:    457 m
    [ATTACK/LAW]    the run: the intruder's attack and the law under test
    wall, sim       wall-clock and simulated seconds since the run started
    b1:GUIDED*      a boat's id and its autopilot's mode; * = armed (no * = disarmed)
    intruder to S   each intruder's TRUE distance to the guarded line S
then one result line per run: outcome, TRUE miss, the run's certificate (the dynamic one for the
team file's hulls and threat, plus the formation error when the intruder set off; the kinematic
eps* beside it; none for the paper's law), eps, W(t0) (the escape margin when the intruder set
off), and where and when it crossed S.
"""


def _speedup(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and 0.1 <= v <= 100):
        raise argparse.ArgumentTypeError(f"must be between 0.1 and 100 (got {text})")
    return v


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be > 0 simulated seconds (got {text})")
    return v


def add_arguments(parser, command):
    parser.epilog = STATUS_KEY
    parser.add_argument("site", nargs="?", default=DEFAULT_SITE, metavar="SITE",
                        help=f"site folder holding team.toml, or the name of a site under configs/ "
                             f"(default {DEFAULT_SITE})")
    parser.add_argument("--attacker", action="append", dest="attackers", choices=ATTACKS,
                        help="attack to run (repeatable; default: " + ", ".join(DEFAULT_ATTACKS) + ")")
    parser.add_argument("--law", choices=LAWS, default="certified",
                        help="law under test; the other law runs too for comparison, unless --no-compare "
                             "or the site's team file refuses it")
    parser.add_argument("--no-compare", action="store_true", dest="no_compare",
                        help="run only --law, without the comparison law")
    parser.add_argument("--speedup", type=_speedup, default=None, metavar="X",
                        help="simulated seconds per wall second for the mock and the daemons, 0.1 to 100 "
                             "(default: the site's [mock] speedup, else 4; the README says how fast a host keeps up)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="report folder (default ./demo-report/<UTC timestamp>/)")
    parser.add_argument("--t-max", type=_seconds, default=None, dest="t_max_s", metavar="S",
                        help="simulated seconds before an undecided intrusion counts as timeout "
                             "(default: three times R's diagonal at v_i, at least 120 s)")
    add_backend_argument(parser)


def law_refusal(base: dict, team_cfg, law: str) -> str | None:
    """Why the site's team file refuses ``law``, in the loader's words, or None if it accepts it.

    The loader is asked (``load_team`` on a copy of the team file with ``team.law = law``), so
    the demo skips exactly the runs the mock world would refuse to start: today the paper law
    on a non-convex R without ``team.allow_nonconvex``.
    """
    import tempfile

    import tomli_w

    from mav_bridge.config import load_team
    from mav_bridge.errors import ConfigError

    cfg = json.loads(json.dumps(base))                 # deep copy of plain TOML data
    cfg.setdefault("team", {})["law"] = law
    cfg.setdefault("site", {})["geojson"] = str(team_cfg.site.geojson_path)
    for table, boat in zip(cfg.get("boat", []), team_cfg.boats):
        if boat.signing_key_file is not None:
            table["signing_key_file"] = str(boat.signing_key_file)
    with tempfile.TemporaryDirectory(prefix="usv-demo-law-") as tmp:
        path = Path(tmp) / "team.toml"
        path.write_text(tomli_w.dumps(cfg))
        try:
            load_team(path)
        except ConfigError as exc:
            text = str(exc)
            return text.removeprefix(f"{exc.file}: ") if exc.file else text
    return None


def plan_laws(base: dict, team_cfg, law: str, compare: bool) -> tuple[list[str], list[str]]:
    """The laws to run and one line for each comparison law skipped (and why).

    ``law`` itself must be accepted (a UsageError otherwise: nothing has started yet).
    """
    reason = law_refusal(base, team_cfg, law) if law != team_cfg.team.law else None
    if reason is not None:
        raise UsageError(f"--law {law}: the site's team file refuses it: {reason}")
    laws, skipped = [law], []
    for other in (l for l in LAWS if l != law) if compare else ():
        reason = law_refusal(base, team_cfg, other) if other != team_cfg.team.law else None
        if reason is None:
            laws.append(other)
        else:
            skipped.append(f"comparison with the {other} law skipped: {reason}")
    return laws, skipped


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


def _run_kept_up(runner, spec, team_cfg, base, speedup, t_max_s, status, *, mock: bool):
    """One run; while the mock could not keep up with the speed-up (``cmd_faults.harness_ok``: its
    setpoints handled seconds late, its clock stalled), run it again at half the speed-up, not below
    1x, as the fault campaign does. A run on an overloaded host measures the host, not the law (the
    boats act on fixes seconds old). Returns (raw, notes); the discarded runs stay on disk."""
    import shutil

    from .cmd_faults import harness_ok

    notes = []
    while True:
        raw = runner(spec, team_cfg, base, speedup, t_max_s, status)
        h = (raw.get("results") or {}).get("harness") or {}
        if not mock or harness_ok(h) or speedup <= 1.0:
            return raw, notes
        keep = spec.folder.with_name(f"{spec.folder.name}-overloaded-{speedup:g}x")
        shutil.rmtree(keep, ignore_errors=True)
        spec.folder.rename(keep)
        slower = max(1.0, speedup / 2.0)
        note = (f"{spec.attack}/{spec.law}: the host did not keep up at {speedup:g}x (setpoints handled "
                f"{float(h.get('setpoint_delay_growth_s', 0)):.2f} s late, clock lost "
                f"{float(h.get('clock_lag_s', 0)):.2f} s); run again at {slower:g}x (the discarded run is in "
                f"{keep.name}/)")
        status.line(f"usv-intercept demo: {note}")
        notes.append(note)
        speedup = slower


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
        raise UsageError(f"[mock] speedup must be between 0.1 and 100 for the demo (got {speedup})")
    runner, speedup = backend_runner(args, run_world, args.speedup, default=speedup)
    attacks = args.attackers or list(DEFAULT_ATTACKS)
    laws, skipped = plan_laws(base, team_cfg, args.law, not args.no_compare)
    t_max_s = args.t_max_s or report.default_t_max_s(team_cfg)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    out = (args.out or Path("demo-report") / stamp).resolve()
    out.mkdir(parents=True, exist_ok=True)

    status = _Status()
    status.line(f"usv-intercept demo: site {site_dir.name}, {len(team_cfg.boats)} boats, "
                f"attacks {', '.join(attacks)}, laws {', '.join(laws)}, speedup {speedup:g}x -> {out}")
    for line in skipped:
        status.line(f"usv-intercept demo: {line}")
    runs, raws = [], []
    t0 = time.monotonic()
    with sigterm_as_interrupt() as interrupted:      # SIGTERM behaves like Ctrl-C
        try:
            for attack in attacks:
                for law in laws:
                    spec = RunSpec(attack, law, out / f"{attack}-{law}")
                    raw, overloaded = _run_kept_up(runner, spec, team_cfg, base, speedup, t_max_s, status,
                                                   mock=getattr(args, "backend", "mock") == "mock")
                    raws.append(raw)
                    skipped.extend(overloaded)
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
    summary = report.write_report(out, team_cfg, site_dir, speedup, time.monotonic() - t0, runs,
                                 notes=skipped + backend_note([r for r in raws if 'backend' in r]),
                                 backend=getattr(args, "backend", "mock"))
    status.line(f"report: {out / 'summary.md'} ({len(summary['runs'])} runs, "
                f"{summary['wall_s']:.1f} s wall at {speedup:g}x)")
    return 0
