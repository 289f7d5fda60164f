"""`usv-intercept daemon TEAM_CONFIG --boat ID`: the guidance daemon of one boat.

Loads and checks the team file before any socket opens (errors exit 2 with one
line), then runs :class:`mav_bridge.daemon.app.Daemon` until SIGINT/SIGTERM.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import sys

from .errors import UsageError

__all__ = ["add_arguments", "run", "setup_logging"]


def add_arguments(parser, command: str) -> None:
    parser.add_argument("team_config", metavar="TEAM_CONFIG", help="team file (team.toml next to site.geojson)")
    parser.add_argument("--boat", required=True, metavar="ID", help="the boat this daemon runs on ([[boat]] id)")
    parser.add_argument("--dry-run", action="store_true",
                        help="connect, read, compute and log the setpoints without sending any setpoint or command")
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"],
                        help="stderr log level (one structured line per event)")
    parser.add_argument("--accept-unsigned-ais", action="store_true",
                        help="with a signing key: also take unsigned AIS_VESSEL on the team link (an AIS gateway "
                             "that cannot sign; anyone on the radio could then inject an intruder)")
    parser.add_argument("--clock-scale", type=float, default=1.0, metavar="X",
                        help="simulation only: run every rate and timeout X times faster (match the mock's --speedup)")


def setup_logging(level: str) -> None:
    from .daemon.app import EventFormatter

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(EventFormatter())
    root = logging.getLogger("mav_bridge")
    root.handlers[:] = [handler]
    root.setLevel(getattr(logging, level))
    root.propagate = False


def run(args) -> int:
    from .config import load_team
    from .daemon.app import Daemon, decision_config, settings_from_team

    if not args.clock_scale > 0:
        raise UsageError(f"--clock-scale must be > 0 (got {args.clock_scale})")
    team = load_team(args.team_config)
    boats = {str(b.id): b for b in team.boats}
    if args.boat not in boats:
        raise UsageError(f"--boat {args.boat!r}: not in {args.team_config} (boats: {', '.join(boats)})")
    boat = boats[args.boat]
    setup_logging(args.log_level)
    settings = dataclasses.replace(settings_from_team(team, boat), accept_unsigned_ais=args.accept_unsigned_ais)
    daemon = Daemon(settings, decision_config(team, boat), clock_scale=args.clock_scale, dry_run=args.dry_run)
    return asyncio.run(daemon.run())
