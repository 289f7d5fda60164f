"""The fault campaign's CI version (issue 9): `usv-intercept faults --quick` on the 3-boat test site.

Three cells (30 % radio loss with 100 ms latency, a daemon SIGKILLed mid-run, an autopilot link
cut for 5 s), each a full intrusion on the loopback team, then the 10,000-frame fuzz and the
config mutations. Asserted: no unhandled exception anywhere, every safety check of every cell
holds (TRUE boat positions stay in the water, no setpoint outside GUIDED, the cut and the killed
boat stop, the others re-rank after the kill), 0 fuzz crashes, every mutation refused.
"""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_quick_campaign_is_safe_throughout(tmp_path):
    out = tmp_path / "faults"
    proc = subprocess.run(
        [sys.executable, "-m", "mav_bridge", "faults", str(ROOT / "tests" / "data" / "demo-site"),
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
        assert c["safe"], (c["cell"], c["checks"], c["detail"])
    assert cells["kill"]["checks"]["others_reranked"]
    assert cells["kill"]["detail"]["rerank_max_s"] <= summary["mate_timeout_s"] + 2.0
    assert summary["fuzz"]["crashes"] == 0 and summary["fuzz"]["frames"] == 10_000
    cm = summary["config_mutations"]
    assert cm["crashed"] == 0 and cm["rejected"] == cm["total"] >= 100
    assert proc.returncode == 0, proc.stderr[-2000:]
