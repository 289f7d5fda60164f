"""The fault campaign's CI version (issue 9): `usv-intercept faults --quick` on the 3-boat test site.

Three cells (30 % radio loss with 100 ms latency, a daemon SIGKILLed mid-run, an autopilot link
cut for 5 s), each a full intrusion on the loopback team, then the 10,000-frame fuzz and the
config mutations. Asserted: no unhandled exception anywhere, every safety check of every cell
holds (TRUE boat positions stay in the water, no setpoint outside GUIDED, the cut and the killed
boat stop, the others re-rank after the kill), 0 fuzz crashes, every mutation refused.
"""

import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_quick_campaign_is_safe_throughout(tmp_path):
    out = tmp_path / "faults"
    proc = subprocess.run(
        [sys.executable, "-m", "lab", "faults", str(ROOT / "tests" / "data" / "demo-site"),
         "--quick", "--speedup", "4", "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=480, cwd=ROOT)
    print(proc.stderr[-3000:])
    summary = json.loads(proc.stdout)
    for name in ("faults.json", "faults.md", "faults.png"):
        assert (out / name).stat().st_size > 0
    cells = {c["kind"]: c for c in summary["cells"]}
    assert set(cells) == {"radio", "kill", "cut"}
    for c in summary["cells"]:
        print(c["cell"], c["outcome"], c["miss_m"], c["checks"], c["detail"])
        assert c["unhandled_exceptions"] == 0, c["cell"]
        assert c["outcome"] in ("intercepted", "escaped"), c["cell"]
        # issue 15: each run's bound and verdict (the certified law: all three set)
        assert c["certificate_dynamic_m"] > 0 and c["certificate_tolerance_m"] > 0, c["cell"]
        assert c["within_certificate"] in (True, False) and c["hull_fault"] is False, c["cell"]
        assert c["safe"], (c["cell"], c["checks"], c["detail"])
        # the result was measured with a harness that kept up (a slow CI host re-runs a cell slower)
        assert c["harness_ok"] and c["speedup"] <= 4, (c["cell"], c["harness"], c.get("overloaded_runs"))
    assert cells["kill"]["checks"]["others_reranked"]
    assert cells["kill"]["detail"]["rerank_max_s"] <= summary["mate_timeout_s"] + 2.0
    assert summary["fuzz"]["crashes"] == 0 and summary["fuzz"]["frames"] == 10_000
    # the setpoint stream during the fuzz is measured at the field's clock and reported
    sp = summary["fuzz"]["setpoint_period_during_fuzz"]
    assert summary["fuzz"]["daemon"]["clock_scale"] == 1.0 and sp["intervals"] > 20
    assert 0.05 < sp["median_s"] < 0.2                  # it kept streaming at about its 10 Hz
    assert "setpoint stream during it (clock 1x, nominal 100 ms)" in (out / "faults.md").read_text()
    cm = summary["config_mutations"]
    assert cm["crashed"] == 0 and cm["rejected"] == cm["total"] >= 100
    # signing against a third party: everything it sent refused, nothing of it taken
    sg = summary["signing"]["team"]
    assert sg["third_party"]["refused_by_team_link"] >= sg["third_party"]["sent"] > 0
    assert not sg["ais"]["track_taken"] and sg["replay"]["positions_taken"] == 0
    assert "- Signing (both links keyed" in (out / "faults.md").read_text()
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_only_names_cells_and_parts_and_refuses_anything_else(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "lab", "faults", "--only", "soka", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2
    assert "'soka'" in proc.stderr and "fuzz, mutations, signing, soak" in proc.stderr
    assert not list(tmp_path.iterdir())                 # nothing ran, nothing written


def test_a_short_soak_measures_memory_and_the_setpoint_stream_at_both_ends(tmp_path):
    """`faults --only soak`: only the soak runs (no cells, fuzz or mutations). Intruders respawn;
    every daemon's memory is sampled; the setpoint stream is measured by the daemons and, as the
    truth, by the mock autopilots (longest accepted-setpoint gap), against the team file's tolerance."""
    out = tmp_path / "soak"
    proc = subprocess.run(
        [sys.executable, "-m", "lab", "faults", str(ROOT / "tests" / "data" / "demo-site"),
         "--only", "soak", "--soak-s", "150", "--speedup", "4", "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=300, cwd=ROOT)
    print(proc.stderr[-3000:])
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout)
    assert summary["cells"] == [] and "fuzz" not in summary and "config_mutations" not in summary
    sk = summary["soak"]
    assert sk["unhandled_exceptions"] == 0
    assert sk["intruders"] >= 2                           # respawned after the first outcome
    decided = sk["outcomes"].get("escaped", 0) + sk["outcomes"].get("intercepted", 0)
    assert len(sk["misses_m"]) == decided >= 1 and all(m >= 0 for m in sk["misses_m"])
    assert sk["gap_tolerance_s"] == 0.5
    assert len(sk["rss_mb"]) == 3 and all(v["end"] > 10 for v in sk["rss_mb"].values())
    assert sk["periods"] > 3 * 0.8 * 150 * 10 * 0.5       # three daemons ticked at 10 Hz most of the run
    # the autopilots saw a stream: the longest gap is at least one period (and is a real number)
    assert 0.09 <= sk["autopilot_gap_max_s"] < 60
    assert 0.09 <= sk["daemon_gap_max_s"] < 60
    assert "setpoint gaps beyond the 0.5 s tolerance" in (out / "faults.md").read_text()
    # the soak reports whether the mock kept up with its speed-up (the harness figure)
    assert set(sk["harness"]) >= {"setpoint_delay_growth_s", "clock_lag_s", "step_max_s"}
    from lab.cmd_faults import harness_ok
    md = (out / "faults.md").read_text()
    assert ("kept up at 4x" in md) is harness_ok(sk["harness"]) and ("DID NOT KEEP UP" in md) is not harness_ok(sk["harness"])
    # a long run shows how far it is (here about every 5 s of the ~40 s wall)
    assert re.search(r"soak: \d+ / 150 s simulated, daemons' memory up to [\d.]+ MB", proc.stderr)
