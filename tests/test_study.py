"""The several-intruder study: ours against the paper's rule, and the `study` CLI."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from guidance import Region
from guidance.certified import certificate
from guidance.multisim import multi_starts, simulate_multi_batch

ROOT = pathlib.Path(__file__).resolve().parent.parent
STRAIGHT = Region([[0, 0], [100, 0], [100, 80], [0, 80]], [[0, 0], [100, 0]])
V_R, V_I, DT = 3.0, 4.2, 0.05


@pytest.mark.parametrize("attacker", ["greedy", "spread", "converge_split"])
def test_ours_captures_at_least_as_many_as_paper22(attacker):
    """Issue 8: fixed small study, 50 seeds, n = 5, m = 2, same starts for both rules;
    eps = the single-intruder certificate of 5 boats + (V_I + V_R) dt."""
    seeds = np.arange(1, 51)
    starts = multi_starts(STRAIGHT, seeds, 2)
    eps = certificate(STRAIGHT, 5, V_R, V_I) + (V_I + V_R) * DT
    rates = {}
    for rule in ("paper22", "ours"):
        res = simulate_multi_batch(STRAIGHT, seeds=seeds, v_r=V_R, v_i=V_I, n=5, m=2, rule=rule,
                                   attacker=attacker, intruder_start=starts, eps_m=eps, dt_s=DT,
                                   t_max_s=150.0)
        assert not np.any(res.outcome == "timeout")
        rates[rule] = res.summary()
    print(f"{attacker}: paper22 capture {rates['paper22']['capture_rate']:.3f} "
          f"(mean miss {rates['paper22']['mean_miss_m']:.2f} m), ours {rates['ours']['capture_rate']:.3f} "
          f"(mean miss {rates['ours']['mean_miss_m']:.2f} m)")
    assert rates["ours"]["intercepted"] >= rates["paper22"]["intercepted"]


def test_a_seed_gives_the_same_outcome_alone_or_in_a_batch():
    seeds = np.array([3, 8, 21])
    kw = dict(v_r=V_R, v_i=V_I, n=5, m=2, rule="ours", attacker="slide", eps_m=3.0, dt_s=DT, t_max_s=150.0)
    batch = simulate_multi_batch(STRAIGHT, seeds=seeds, **kw)
    for b, s in enumerate(seeds):
        one = simulate_multi_batch(STRAIGHT, seeds=[s], **kw)
        assert one.outcome[0].tolist() == batch.outcome[b].tolist()
        np.testing.assert_allclose(one.miss_m[0], batch.miss_m[b], atol=1e-9)


def test_every_intruder_ends_on_s_with_its_miss_measured():
    """Crossings are interpolated: the miss is the distance along S to the nearest boat then."""
    res = simulate_multi_batch(STRAIGHT, seeds=[5], v_r=V_R, v_i=V_I, n=5, m=3, rule="paper22",
                               attacker="straight", eps_m=1.0, dt_s=DT, t_max_s=150.0, record=True)
    for j in range(3):
        assert np.isfinite(res.s_cross_m[0, j])
        end = res.intruders_xy_m[-1, 0, j]
        assert abs(end[1]) < 1e-9                        # stopped on S (y = 0)
        assert res.s_cross_m[0, j] == pytest.approx(end[0], abs=1e-9)


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "lab", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def test_cli_study_multi_json_table_and_plot(tmp_path):
    out = tmp_path / "bars.png"
    p = _cli("study", "multi", "--seeds", "6", "--m", "2", "--n", "5", "--attackers", "greedy,spread",
             "--json", "--plot", str(out))
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    assert {(r["attacker"], r["rule"]) for r in rep["rows"]} == {
        (a, r) for a in ("greedy", "spread") for r in ("paper22", "ours")}
    for r in rep["rows"]:
        assert r["intruders"] == 12 and 0.0 <= r["capture_rate"] <= 1.0
        assert r["worst_miss_m"] >= r["mean_miss_m"] >= 0.0
    assert out.stat().st_size > 10_000
    assert "4/4" in p.stderr                             # the progress bar reached the end
    # issue 15: the single-intruder certificates per site and n, dynamic beside kinematic (the built-in
    # sites name no hull limits: the two agree)
    for site, per_n in rep["certificates"].items():
        c = per_n["5"]
        assert c["certificate_kinematic_m"] > 0
        assert c["certificate_dynamic_m"] == pytest.approx(c["certificate_kinematic_m"])
    t = _cli("study", "multi", "--seeds", "4", "--m", "2", "--n", "5", "--attackers", "straight")
    assert t.returncode == 0, t.stderr
    assert "paper22 capture" in t.stdout and "total ours" in t.stdout
    assert "certificates of" in t.stdout and "m dynamic (k' = " in t.stdout and "m kinematic" in t.stdout


def test_cli_study_errors_are_one_line(tmp_path):
    p = _cli("study", "multi", "--sites", "nowhere", "--seeds", "2")
    assert p.returncode == 2 and "nowhere" in p.stderr and "Traceback" not in p.stderr
    p = _cli("study", "multi", "--attackers", "teleport", "--seeds", "2")
    assert p.returncode == 2 and "teleport" in p.stderr and "Traceback" not in p.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "configs/scenarios/paper-two-intruders.toml").read_text()
                   .replace("start = [[75, 75], [25, 75]]", "start = [[75, 75], [25, 95]]"))
    p = _cli("study", "scenario", str(bad))
    assert p.returncode == 2 and "intruder.start" in p.stderr and "Traceback" not in p.stderr


def test_cli_study_scenario_paper_figures(tmp_path):
    """configs/scenarios/paper-two-intruders.toml (the paper's figures 6-8), both rules (dt 0.05 here)."""
    out = tmp_path / "two.png"
    sc = tmp_path / "two.toml"
    sc.write_text((ROOT / "configs/scenarios/paper-two-intruders.toml").read_text().replace("dt = 0.01", "dt = 0.05"))
    p = _cli("study", "scenario", str(sc), "--json", "--plot", str(out))
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    for rule in ("paper22", "ours"):
        assert [i["outcome"] for i in rep["rules"][rule]["intruders"]] == ["intercepted", "intercepted"]
    assert out.stat().st_size > 20_000
