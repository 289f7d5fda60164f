"""The `usv-intercept` command: every subcommand, the boat's and the lab's.

The boat-side commands (``mav_bridge.cli.COMMANDS``) and the world's ``mock`` are
gathered here with the lab's; dispatch is ``mav_bridge.cli.dispatch``.
"""

from __future__ import annotations

import sys

from mav_bridge.cli import COMMANDS as BOAT_COMMANDS
from mav_bridge.cli import dispatch

__all__ = ["main", "COMMANDS"]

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


def main(argv: list[str] | None = None) -> int:
    return dispatch(list(sys.argv[1:] if argv is None else argv), COMMANDS, "usv-intercept")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
