"""One loopback run: the mock world and one daemon process per boat, supervised.

Used by the demo and the fault campaign. ``run_world`` writes a team file
for the run (free loopback ports, the law, ``engage = "auto"``), starts the
mock world and the daemons exactly as a user would by hand, polls the mock's
trace and results, calls the supervisor's hook on every poll (the fault
campaign kills a daemon there), and stops everything however the run ends.
"""

from __future__ import annotations

import json
import re
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import tomli_w

from .procs import ChildFailed, ProcessGroup, free_udp_ports, python_cmd

__all__ = ["RunSpec", "RunContext", "run_world", "load_trace", "last_trace", "go_time",
           "daemon_exit_stats", "GPS_LOCK_S"]

#: the mock's cold start (a real ArduPilot SITL takes 42-45 s, DESIGN sec. 7), shortened for loopback runs
GPS_LOCK_S = 5.0


@dataclass
class RunSpec:
    """What one run is: the attack, the law, its folder, and extra mock arguments (faults)."""

    attack: str
    law: str
    folder: Path
    mock_args: list[str] = field(default_factory=list)
    label: str = ""

    @property
    def name(self) -> str:
        return self.label or f"{self.attack}/{self.law}"


@dataclass
class RunContext:
    """What a supervisor's poll hook sees: the children and the latest trace record."""

    spec: RunSpec
    group: ProcessGroup
    daemons: dict
    wall_s: float
    record: dict | None
    notes: dict = field(default_factory=dict)

    @property
    def sim_t_s(self) -> float | None:
        return None if self.record is None else float(self.record.get("t_s", 0.0))


def write_team(base: dict, spec: RunSpec, site_geojson: Path, ports: list[int], speedup: float,
               overrides: dict | None = None) -> Path:
    """The run's team file: the site's, with free ports, the law, engage auto and ``overrides``."""
    cfg = json.loads(json.dumps(base))            # deep copy of plain TOML data
    for table, values in (overrides or {}).items():
        cfg.setdefault(table, {}).update(values)
    cfg.setdefault("site", {})["geojson"] = str(site_geojson)
    team = cfg.setdefault("team", {})
    team["law"] = spec.law
    team["engage"] = "auto"
    boats = cfg["boat"]
    for i, boat in enumerate(boats):
        boat["autopilot"] = f"udpout:127.0.0.1:{ports[2 * i]}"
        boat["team_link"] = f"udpout:127.0.0.1:{ports[2 * i + 1]}"
    mock = cfg.setdefault("mock", {})
    mock["attacker"] = spec.attack
    mock["speedup"] = speedup
    mock["ground_station"] = ""
    spec.folder.mkdir(parents=True, exist_ok=True)
    path = spec.folder / "team.toml"
    path.write_text("# generated for one loopback run (usv-intercept demo / faults)\n" + tomli_w.dumps(cfg))
    return path


def read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def last_trace(path: Path):
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 8192))
            lines = f.read().decode(errors="replace").strip().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        try:
            return json.loads(line)
        except ValueError:
            continue
    return None


def status_text(spec: RunSpec, wall_s: float, rec, site) -> str:
    if rec is None:
        return f"[{spec.name}] {wall_s:5.1f}s  starting..."
    boats = " ".join(
        f"{bid}:{(b[4] if len(b) > 4 else '?')}{'*' if len(b) > 5 and b[5] else ''}"
        for bid, b in sorted(rec.get("boats", {}).items())
    )
    dist = []
    for mmsi, pos in sorted(rec.get("intruders", {}).items()):
        x = site.frame.to_local(pos[0], pos[1])
        _, d = site.boundary.project([[float(x[0]), float(x[1])]])
        dist.append(f"{float(d[0]):6.0f} m")
    return (f"[{spec.name}] wall {wall_s:5.1f}s sim {rec.get('t_s', 0):6.1f}s  "
            f"{boats}  intruder to S: {', '.join(dist) or '-'}")


def watch_run(spec, team_cfg, group, world, world_name: str, daemons: dict, notes: dict, trace_path,
              status, on_poll, started: float, wall_limit_s: float, every=None) -> None:
    """Poll a run every 0.25 s until its world exits: ``every()`` (if given), then the process group
    (a daemon that died is a failure of the run), the status line from the world's trace and
    ``on_poll``. A world that exits non-zero, or a run past ``wall_limit_s``, raises ChildFailed."""
    while True:
        time.sleep(0.25)
        wall_s = time.monotonic() - started
        if every is not None:
            every()
        group.check()
        rc = world.popen.poll()
        record = last_trace(trace_path)
        status.update(status_text(spec, wall_s, record, team_cfg.site))
        if on_poll is not None:
            on_poll(RunContext(spec, group, daemons, wall_s, record, notes))
        if rc is not None:
            if rc != 0:
                raise ChildFailed(f"{world_name} exited with code {rc}; last lines of "
                                  f"{world.log_path}:\n{world.tail()}")
            return
        if wall_s > wall_limit_s:
            raise ChildFailed(f"run {spec.name} did not finish in {wall_limit_s:.0f} s wall "
                              f"(log: {world.log_path})")


def run_world(spec: RunSpec, team_cfg, base: dict, speedup: float, t_max_s: float, status, *,
              on_poll=None, team_overrides: dict | None = None) -> dict:
    """Run one intrusion end to end; returns results, paths, t0 and daemon counters.

    ``status.update(text)`` gets a one-line progress text on every poll;
    ``on_poll(RunContext)`` (optional) may act on the children (kill a daemon,
    marking it ``expect_exit``). Raises ChildFailed naming any child that failed.
    """
    n = len(team_cfg.boats)
    ports = free_udp_ports(2 * n)
    team_path = write_team(base, spec, team_cfg.site.geojson_path, ports, speedup, team_overrides)
    results_path = spec.folder / "results.json"
    trace_path = spec.folder / "trace.jsonl"
    tlog_dir = spec.folder / "tlogs"
    for p in (results_path, trace_path):
        p.unlink(missing_ok=True)
    started = time.monotonic()
    with ProcessGroup() as group:
        mock = group.start(
            "mock world",
            python_cmd("mock", str(team_path), "--speedup", f"{speedup:g}", "--attacker", spec.attack,
                       "--results", str(results_path), "--trace", str(trace_path),
                       "--tlog-dir", str(tlog_dir), "--exit-when-done", "--t-max", f"{t_max_s:g}",
                       "--gps-lock", f"{GPS_LOCK_S:g}", *spec.mock_args),
            spec.folder / "mock.log",
            expect_exit=True,
        )
        time.sleep(0.5)
        if mock.popen.poll() is not None:
            raise ChildFailed(f"mock world exited with code {mock.popen.returncode} at start; "
                              f"last lines of {mock.log_path}:\n{mock.tail()}")
        daemons = {b.id:
            group.start(f"daemon {b.id}",
                        python_cmd("daemon", str(team_path), "--boat", b.id, "--clock-scale", f"{speedup:g}"),
                        spec.folder / f"daemon-{b.id}.log")
            for b in team_cfg.boats
        }
        notes: dict = {}
        watch_run(spec, team_cfg, group, mock, "mock world", daemons, notes, trace_path, status, on_poll,
                  started, t_max_s / speedup + 60.0)
        codes = group.stop([d for d in daemons.values() if d.popen.poll() is None] +
                           [d for d in daemons.values() if d.popen.poll() is not None])
    expected = {d.name for d in daemons.values() if d.expect_exit}
    bad = {name: rc for name, rc in codes.items()
           if rc not in (0, -signal.SIGTERM) and name not in expected}
    if bad:
        raise ChildFailed(f"daemons did not stop cleanly: {bad}")
    results = read_json(results_path)
    if not results or not results.get("intruders"):
        raise ChildFailed(f"mock world wrote no results to {results_path}")
    return {"wall_s": time.monotonic() - started, "results": results, "team_path": team_path,
            "trace_path": trace_path, "tlog_dir": tlog_dir,
            "t_go_s": results.get("t_go_s", go_time(mock.log_path)),
            "daemon_stats": {b.id: daemon_exit_stats(spec.folder / f"daemon-{b.id}.log")
                             for b in team_cfg.boats},
            "exit_codes": codes, "notes": notes, "folder": spec.folder}


_GO = re.compile(r"intruders set off at t=\s*([0-9.]+)")
_KV = re.compile(r"(\w+)=(\S+)")


def go_time(mock_log: Path) -> float | None:
    """Simulated time at which the intruders set off (t0), from the mock's event log."""
    try:
        m = _GO.search(mock_log.read_text(errors="replace"))
    except OSError:
        return None
    return float(m.group(1)) if m else None


def daemon_exit_stats(log: Path) -> dict:
    """Counters of a daemon's final ``event=exit`` log line (setpoints sent, missed periods...)."""
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        return {}
    for line in reversed(lines):
        if "event=exit" in line:
            out = {}
            for k, v in _KV.findall(line):
                try:
                    out[k] = float(v) if "." in v else int(v)
                except ValueError:
                    pass
            return out
    return {}


def load_trace(path: Path) -> list[dict]:
    """Every record of a mock trace file (JSON lines); a torn last line is skipped."""
    out = []
    with open(path) as f:
        for line in f:
            try:
                out.append(json.loads(line))
            except ValueError:
                continue
    return out
