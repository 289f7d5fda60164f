"""The `usv-intercept` command: one entry point, one module per subcommand.

Each subcommand lives in its own module exposing ``add_arguments(parser, command)``
and ``run(args) -> int`` (``args.command`` names the subcommand); this file only dispatches, so importing the heavy parts
(MAVSDK, matplotlib) happens only for the subcommand that needs them.
Configuration and usage errors print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from guidance import GuidanceError

from .errors import ConfigError, UsageError

__all__ = ["main", "COMMANDS"]

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "example": ("mav_bridge.cmd_example", "the paper's five-boat setting: margin, worst point, each boat's command"),
    "check": ("mav_bridge.cmd_scenario", "check a scenario: escape margin, paper condition, certificate, team sizes"),
    "simulate": ("mav_bridge.cmd_scenario", "simulate a scenario with the kinematic simulator"),
    "site": ("mav_bridge.cmd_site", "show a site (GeoJSON + team file): length, frame, certificate, map"),
    "mock": ("sitl_mock.cli", "run the mock world: autopilots, radio hub, intruder actor"),
    "daemon": ("mav_bridge.cmd_daemon", "run the guidance daemon for one boat"),
    "demo": ("mav_bridge.cmd_demo", "run a whole team over MAVLink on loopback and write a report"),
    "study": ("mav_bridge.cmd_study", "Monte Carlo studies (several intruders)"),
    "faults": ("mav_bridge.cmd_faults", "fault campaign: radio loss, latency, lost boats, fuzzing"),
}


def _top_parser(available: dict[str, tuple[str, str]]) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="usv-intercept",
        description="Guidance for a team of autonomous boats guarding a line against faster intruders.",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_) in available.items():
        sub.add_parser(name, help=help_, add_help=False)
    return p


def _available() -> dict[str, tuple[str, str]]:
    out = {}
    for name, (mod, help_) in COMMANDS.items():
        if importlib.util.find_spec(mod) is not None:
            out[name] = (mod, help_)
    return out


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    available = _available()
    if not argv or argv[0] not in available:
        top = _top_parser(available)
        if not argv or argv[0] in ("-h", "--help"):
            top.print_help()
            return 0 if argv else 2
        top.print_usage(sys.stderr)
        print(f"usv-intercept: error: unknown command {argv[0]!r} "
              f"(choose from {', '.join(available)})", file=sys.stderr)
        return 2
    name = argv[0]
    module = importlib.import_module(available[name][0])
    parser = argparse.ArgumentParser(prog=f"usv-intercept {name}", description=available[name][1])
    module.add_arguments(parser, name)
    args = parser.parse_args(argv[1:])
    args.command = name
    try:
        return int(module.run(args) or 0)
    except (ConfigError, UsageError, GuidanceError) as exc:
        print(f"usv-intercept {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:                       # `usv-intercept ... | head`
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
