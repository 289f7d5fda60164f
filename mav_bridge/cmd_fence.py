"""`fence upload|download|check TEAM_CONFIG --boat ID`: the autopilot's geofence from the site.

Boat-side software (``python -m mav_bridge fence ...``, also ``usv-intercept fence ...``): it
connects on the boat's autopilot link from the team file, or on ``--connect`` (an extra endpoint
of the autopilot, e.g. a SITL's ``tcp:127.0.0.1:5762``, when a daemon holds the first link).

- ``upload``: the site's fence (``mav_bridge.fence``) with the mission protocol, then the fence
  parameters (ArduPilot: FENCE_TYPE polygon, FENCE_ACTION, FENCE_ENABLE; PX4: GF_ACTION), then
  downloads it back and compares;
- ``download``: prints what the autopilot holds (``--json`` for scripts);
- ``check``: exit 0 when the autopilot's fence and parameters match the site's, 1 when they do
  not (what differs, one line each), 3 when the autopilot does not answer.
"""

from __future__ import annotations

import asyncio
import json
import sys

from .errors import UsageError

__all__ = ["add_arguments", "run", "fence_session", "EXIT_MISMATCH", "EXIT_NO_LINK"]

EXIT_MISMATCH = 1
EXIT_NO_LINK = 3
#: our component id on the autopilot link (MAV_COMP_ID_MISSIONPLANNER: not the daemon's 191)
FENCE_COMPONENT = 190
HEARTBEAT_WAIT_S = 10.0


def add_arguments(parser, command: str) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    for name, help_ in (("upload", "upload the site's fence and fence parameters, then verify them"),
                        ("download", "print the fence the autopilot holds"),
                        ("check", "exit 0 if the autopilot's fence matches the site's, 1 if not, 3 if no answer")):
        p = sub.add_parser(name, help=help_, description=help_)
        p.add_argument("team_config", metavar="TEAM_CONFIG",
                       help="team file, its folder, or a site name under configs/")
        p.add_argument("--boat", required=True, metavar="ID", help="the boat whose autopilot to talk to")
        p.add_argument("--connect", metavar="CONN", default=None,
                       help="connection string to use instead of the boat's autopilot link "
                            "(default: the team file's [[boat]] autopilot)")
        p.add_argument("--timeout", type=float, default=HEARTBEAT_WAIT_S, metavar="S",
                       help=f"seconds to wait for the autopilot's heartbeat (default {HEARTBEAT_WAIT_S:g})")
        if name != "upload":
            p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def run(args) -> int:
    from .config import load_team
    from .config.team import fence_config
    from .fence import site_fence

    team = load_team(args.team_config)          # a file, its folder, or a shipped site's name
    boat = team.boat(args.boat)
    if not args.timeout > 0:
        raise UsageError(f"--timeout must be > 0 seconds (got {args.timeout:g})")
    cfg = fence_config(team)
    fence = site_fence(team.site, cfg.margin_m, cfg.max_vertices)
    conn = args.connect or boat.autopilot
    if args.connect is not None:
        from .config import validate_connection

        problem = validate_connection(args.connect)
        if problem:
            raise UsageError(f"--connect {args.connect!r}: {problem}")
    report = asyncio.run(fence_session(args.action, team, boat, fence, cfg.action, conn, args.timeout))
    _print(args, report, fence)
    if report.get("error"):
        return EXIT_NO_LINK if report.get("no_link") else EXIT_MISMATCH
    if args.action in ("upload", "check") and report["differences"]:
        return EXIT_MISMATCH
    return 0


async def fence_session(action: str, team, boat, fence, fence_action: str, conn: str, timeout_s: float) -> dict:
    """Open ``conn``, wait for the autopilot's heartbeat and run :func:`fence_exchange`. Returns its
    report (``error`` set, with ``no_link``, when the autopilot did not answer)."""
    from .daemon.links import make_link
    from .fence import fence_exchange
    from .mission import MissionClient

    client: MissionClient | None = None

    def on_message(msg, _link):
        if client is not None:
            client.handle(msg)

    link = make_link(conn, key=f"boat {boat.id!r} autopilot", src_system=boat.sysid,
                     src_component=FENCE_COMPONENT, name="fence", on_message=on_message)
    key = boat.signing_key()
    if key is not None:
        link.setup_signing(key)
    head = {"boat": boat.id, "connection": conn}
    try:
        await link.open()
        client = MissionClient(link, boat.sysid, 1)
        hb = await _heartbeat(link, client, timeout_s)
        if hb is None:
            return {**head, "action": action, "flavour": boat.flavour, "fence": fence.summary(), "differences": [],
                    "error": f"no HEARTBEAT from system {boat.sysid} on {conn} within {timeout_s:g} s",
                    "no_link": True}
        report = await fence_exchange(client, action, fence, fence_action, boat.flavour, frame=team.site.frame,
                                      autopilot_type=hb.autopilot, params_table=team.autopilot_params)
        return {**head, **report}
    except OSError as exc:
        return {**head, "action": action, "flavour": boat.flavour, "fence": fence.summary(), "differences": [],
                "error": f"cannot open {conn}: {exc}", "no_link": True}
    finally:
        link.close()


async def _heartbeat(link, client, timeout_s: float):
    """Wait for the autopilot's heartbeat, sending ours once a second so a UDP autopilot hears us."""
    from .daemon.links import mavlink2

    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while loop.time() < end:
        link.send(link.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                            mavlink2.MAV_STATE_ACTIVE))
        hb = await client.heartbeat(min(1.0, max(0.0, end - loop.time())))
        if hb is not None:
            return hb
    return None


def _print(args, report: dict, fence) -> None:
    if getattr(args, "json", False):
        json.dump(report, sys.stdout, indent=1)
        sys.stdout.write("\n")
        return
    out = sys.stdout
    if report.get("error"):
        print(f"fence {args.action}: boat {report['boat']}: {report['error']}", file=sys.stderr)
        return
    f = report["fence"]
    kinds = ", ".join(f"{p['kind']} {p['vertices']}" for p in f["polygons"])
    print(f"site fence: {f['vertices']} vertices ({kinds}), margin {f['margin_m']:g} m, "
          f"at most {f['deviation_m']:.2f} m beyond the margin (simplified at {f['tolerance_m']:g} m)", file=out)
    print(f"autopilot holds {len(report['autopilot_items'])} fence items; parameters "
          + ", ".join(f"{k} {v:g}" for k, v in report["parameters"].items()), file=out)
    if report["differences"]:
        print(f"DIFFERS from the site's fence ({len(report['differences'])}):", file=out)
        for d in report["differences"]:
            print(f"  {d}", file=out)
    else:
        print("matches the site's fence", file=out)
