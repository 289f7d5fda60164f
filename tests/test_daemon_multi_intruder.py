"""Five boats, two intruders over loopback (issue 8): every boat reports an assignment and both
intruders are answered.

The mock world and one daemon process per boat run exactly as in the demo
(lab.loopback.run_world). Each daemon decides with guidance.assign (our
assignment by default) from the AIS tracks and team-mates it hears; its
structured log says which intruder it answers (`event=assigned`). The mock
judges both intrusions on TRUE positions.
"""

import re
import tomllib
from pathlib import Path

from mav_bridge.config import load_team
from lab.loopback import RunSpec, run_world

SITE = Path(__file__).resolve().parent / "data" / "two-intruders-site"
ASSIGNED = re.compile(r"event=assigned .*intruder (\d+) assigned")


class _Silent:
    def update(self, text):
        pass


def test_five_daemons_answer_both_intruders(tmp_path):
    team = load_team(SITE / "team.toml")
    with open(SITE / "team.toml", "rb") as f:
        base = tomllib.load(f)
    spec = RunSpec("greedy", "certified", tmp_path / "run", mock_args=["--seed", "3"])
    raw = run_world(spec, team, base, speedup=4.0, t_max_s=150.0, status=_Silent())
    mmsis = {int(r["mmsi"]) for r in raw["results"]["intruders"]}
    assert len(mmsis) == 2
    assert all(r["outcome"] in ("intercepted", "escaped") for r in raw["results"]["intruders"]), raw["results"]
    answered, first = {}, {}
    for b in team.boats:
        found = [int(m) for m in ASSIGNED.findall((raw["folder"] / f"daemon-{b.id}.log").read_text())]
        answered[b.id] = set(found)
        first[b.id] = found[0] if found else None
    print("first assignment per boat:", first, "all:", {b: sorted(v) for b, v in answered.items()},
          [(r["mmsi"], r["outcome"], round(r["miss_m"], 2)) for r in raw["results"]["intruders"]])
    assert all(first.values()), f"a boat never reported an assignment: {first}"
    # both intruders are answered (which boat answers which first depends on when each daemon
    # first heard each AIS track, so the assertion is on the whole run, not on the first plan)
    assert set().union(*answered.values()) == mmsis, f"not both intruders answered: {answered}"
    # what a ground station sees: NAMED_VALUE_INT target_id carries each MMSI exactly (a float32 could not)
    from test_daemon_integration import _tlog

    sent = set()
    for b in team.boats:
        sent |= {int(m.value) for _, m in _tlog(raw["folder"] / "tlogs" / f"{b.id}.tlog")
                 if m.get_type() == "NAMED_VALUE_INT" and m.name == "target_id"}
    assert mmsis <= sent <= mmsis | {0}, (sent, mmsis)
