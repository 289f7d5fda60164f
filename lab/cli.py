"""The `usv-intercept` command: every subcommand, the boat's and the lab's.

The boat-side commands (``mav_bridge.cli.COMMANDS``) and the world's ``mock`` are
gathered here with the lab's; dispatch is ``mav_bridge.cli.dispatch``.

The top level (``usv-intercept``, ``--help``, ``--version``, an unknown command)
is answered here. Every subcommand's parser is a ``mav_bridge.cli.CommandParser``:
a bad command-line value is one line, ``prog: error: message``, with exit code
2 (no usage block), and ``--help`` shows each option's default.
"""

from __future__ import annotations

import importlib.util
import sys

from mav_bridge.cli import COMMANDS as BOAT_COMMANDS
from mav_bridge.cli import DESCRIPTION, CommandParser, dispatch

__all__ = ["main", "COMMANDS", "PROG", "version"]

PROG = "usv-intercept"

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "example": ("lab.cmd_example", "the paper's five-boat setting: margin, worst point, each boat's command"),
    "check": ("lab.cmd_scenario", "check a scenario: escape margin, paper condition, certificate, team sizes"),
    "simulate": ("lab.cmd_scenario", "simulate a scenario with the kinematic simulator"),
    "site": ("lab.cmd_site", "show a site (GeoJSON + team file): length, frame, certificate, map"),
    "mock": ("sitl_mock.cli", "run the mock world: autopilots, radio hub, intruder actor"),
    **BOAT_COMMANDS,
    "demo": ("lab.cmd_demo", "run a whole team over MAVLink on loopback and write a report"),
    "study": ("lab.cmd_study", "Monte Carlo studies (several intruders)"),
    "faults": ("lab.cmd_faults", "fault campaign: radio loss, latency, lost boats, fuzzing"),
}


def version() -> str:
    """The installed package's version (``importlib.metadata``)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as _version

    try:
        return _version("usv-intercept")
    except PackageNotFoundError:          # pragma: no cover - running from a tree that was never installed
        return "unknown (not installed)"


def _available() -> dict[str, tuple[str, str]]:
    return {name: entry for name, entry in COMMANDS.items() if importlib.util.find_spec(entry[0]) is not None}


def _top_parser(available: dict[str, tuple[str, str]]) -> CommandParser:
    p = CommandParser(prog=PROG, description=DESCRIPTION,
                  epilog=f"'{PROG} COMMAND --help' describes a command's arguments.")
    p.add_argument("--version", action="version", version=f"{PROG} {version()}",
                   help="print the version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_) in available.items():
        sub.add_parser(name, help=help_, add_help=False)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    available = _available()
    if not argv or argv[0] not in available:
        top = _top_parser(available)
        if not argv or argv[0] in ("-h", "--help"):
            top.print_help()
            return 0 if argv else 2
        if argv[0] in ("--version", "-V"):
            print(f"{PROG} {version()}")
            return 0
        print(f"{PROG}: error: unknown command {argv[0]!r} (choose from {', '.join(available)})",
              file=sys.stderr)
        return 2
    return dispatch(argv, COMMANDS, PROG)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
