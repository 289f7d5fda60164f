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
from pathlib import Path

from .errors import UsageError

__all__ = ["add_arguments", "run", "fence_parameters", "fence_session", "EXIT_MISMATCH", "EXIT_NO_LINK"]

EXIT_MISMATCH = 1
EXIT_NO_LINK = 3
#: our component id on the autopilot link (MAV_COMP_ID_MISSIONPLANNER: not the daemon's 191)
FENCE_COMPONENT = 190
HEARTBEAT_WAIT_S = 10.0
#: ArduPilot FENCE_ACTION for Rover, PX4 GF_ACTION
_ARDUPILOT_ACTION = {"report": 0, "rtl": 1, "hold": 2}
_PX4_ACTION = {"report": 1, "hold": 2, "rtl": 3}
#: ArduPilot FENCE_TYPE bit of the polygon fence
_FENCE_TYPE_POLYGON = 4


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


def fence_parameters(flavour: str, action: str) -> list[tuple[str, float, bool]]:
    """(name, value, int32) of the fence parameters to set, in the order to set them."""
    if flavour == "px4":
        return [("GF_ACTION", _PX4_ACTION[action], True)]
    return [("FENCE_TYPE", _FENCE_TYPE_POLYGON, False), ("FENCE_ACTION", _ARDUPILOT_ACTION[action], False),
            ("FENCE_ENABLE", 1, False)]


def run(args) -> int:
    from .config import load_team, resolve_site
    from .config.team import fence_config
    from .fence import site_fence

    p = Path(args.team_config)
    team = load_team(p if p.exists() else resolve_site(args.team_config))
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
    """Talk to one autopilot: ``action`` is upload | download | check. Returns a report dict
    (``error`` set when the link or a transfer failed; ``differences`` lists what does not match)."""
    from .daemon.links import make_link, mavlink2
    from .fence import FenceItem, compare_items
    from .mission import MISSION_TYPES, MissionClient, MissionError, MissionItem

    client: MissionClient | None = None

    def on_message(msg, _link):
        if client is not None:
            client.handle(msg)

    link = make_link(conn, key=f"boat {boat.id!r} autopilot", src_system=boat.sysid,
                     src_component=FENCE_COMPONENT, name="fence", on_message=on_message)
    key = boat.signing_key()
    if key is not None:
        link.setup_signing(key)
    report: dict = {"boat": boat.id, "connection": conn, "action": action, "flavour": boat.flavour,
                    "fence": fence.summary(), "differences": []}
    try:
        await link.open()
        client = MissionClient(link, boat.sysid, 1)
        hb = await _heartbeat(link, client, timeout_s)
        if hb is None:
            report.update(error=f"no HEARTBEAT from system {boat.sysid} on {conn} within {timeout_s:g} s",
                          no_link=True)
            return report
        ap = {mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", mavlink2.MAV_AUTOPILOT_PX4: "px4"}.get(hb.autopilot)
        if ap is not None and ap != boat.flavour:
            report.update(error=f"the autopilot is {ap}, the team file says flavour {boat.flavour!r}")
            return report
        want = fence.items()
        params = fence_parameters(boat.flavour, fence_action)
        bytewise = boat.flavour == "px4"
        if action == "upload":
            items = [MissionItem(command=i.command, frame=i.frame, param1=float(i.vertex_count), x=i.lat_e7,
                                 y=i.lon_e7, autocontinue=0) for i in want]
            await client.upload(items, MISSION_TYPES["fence"])
            for name, value, int32 in params:
                await client.set_param(name, value, int32=int32, bytewise=bytewise)
        got_items = await client.download(MISSION_TYPES["fence"])
        got = [FenceItem(int(m.command), int(round(m.param1)), int(m.x), int(m.y), int(m.frame)) for m in got_items]
        report["autopilot_items"] = [{"command": g.command, "vertex_count": g.vertex_count, "lat_e7": g.lat_e7,
                                      "lon_e7": g.lon_e7, "frame": g.frame} for g in got]
        report["differences"] = compare_items(want, got, team.site)
        report["parameters"] = {}
        for name, value, int32 in params:
            have = await client.get_param(name, int32=int32, bytewise=bytewise)
            report["parameters"][name] = have
            if name == "FENCE_TYPE":
                if not int(have) & _FENCE_TYPE_POLYGON:
                    report["differences"].append(f"FENCE_TYPE {have:g} has no polygon bit ({_FENCE_TYPE_POLYGON})")
            elif abs(have - value) > 1e-6:
                report["differences"].append(f"{name} is {have:g}, want {value:g}")
        report["resent"] = client.resent
    except MissionError as exc:
        report["error"] = str(exc)
    except OSError as exc:
        report.update(error=f"cannot open {conn}: {exc}", no_link=True)
    finally:
        link.close()
    return report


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
