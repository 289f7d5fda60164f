"""``usv-intercept example``: the paper's five-boat setting, margin, worst point, commands.

The printed numbers must be the guidance core's (recomputed here), the wording
must not present W <= eps as a guarantee (DESIGN sec. 3), bad values exit 2
with one line naming the option.
"""

import json

import numpy as np
import pytest

from guidance import Region, escape_margin, paper_law, side_maxima, static_barrier
from lab import cmd_example
from lab.cli import main


def run_cli(capsys, *argv):
    rc = main(["example", *argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_text_output_has_margin_worst_point_and_commands(capsys):
    rc, out, err = run_cli(capsys)
    assert rc == 0 and err == ""
    region = Region(cmd_example.REGION_XY, cmd_example.S_XY)
    c = static_barrier(region.boundary.length_m, 5)
    w, s = escape_margin(region, c, cmd_example.INTRUDER_XY, 3.0, 4.2)
    assert f"escape margin W = {w:+.3f} m" in out
    assert f"worst point: s = {s:.3f} m" in out
    assert "V_R = 3 m/s, V_I = 4.2 m/s" in out
    u = paper_law(region, c, cmd_example.INTRUDER_XY, 3.0, 4.2)
    rows = [line.split() for line in out.splitlines() if line.strip()[:1].isdigit()]
    assert [int(r[0]) for r in rows] == [1, 2, 3, 4, 5]
    printed = [float(next(t for t in r if t[:1] in "+-" and t.endswith(".00") or t == "+0.00")) for r in rows]
    assert printed == pytest.approx(u)
    for r, ui in zip(rows, u):
        assert " ".join(r).endswith("toward P2" if ui > 0 else "toward P1" if ui < 0 else "hold")
    # the wording: W <= eps is never offered as a guarantee
    assert "NOT a guarantee of interception" in out
    assert "guarantee" not in out.replace("NOT a guarantee", "")


def test_json_output_matches_the_core(capsys):
    rc, out, _ = run_cli(capsys, "--json", "--intruder", "30", "5", "--eps", "1")
    assert rc == 0
    data = json.loads(out)
    region = Region(cmd_example.REGION_XY, cmd_example.S_XY)
    c = static_barrier(region.boundary.length_m, 5)
    w, s = escape_margin(region, c, (30.0, 5.0), 3.0, 4.2)
    m_minus, m_plus = side_maxima(region, c, (30.0, 5.0), 3.0, 4.2)
    assert data["escape_margin_m"] == pytest.approx(w, abs=1e-12)
    assert data["worst_point"]["s_m"] == pytest.approx(s, abs=1e-12)
    np.testing.assert_allclose(data["worst_point"]["xy_m"], region.boundary.point_at(s))
    assert [b["index"] for b in data["boats"]] == [1, 2, 3, 4, 5]
    np.testing.assert_allclose([b["m_minus_m"] for b in data["boats"]], m_minus)
    np.testing.assert_allclose([b["m_plus_m"] for b in data["boats"]], m_plus)
    np.testing.assert_allclose([b["u_m_s"] for b in data["boats"]], paper_law(region, c, (30.0, 5.0), 3.0, 4.2))
    assert data["k"] == pytest.approx(3.0 / 4.2)
    assert data["margin_error_bound_m"] == 0.0
    assert "NOT a guarantee" in data["not_a_guarantee"]
    assert data["verdict"].startswith("W > eps" if w > 1 else "W <= eps")


def test_custom_boats_and_faster_boats(capsys):
    rc, out, _ = run_cli(capsys, "--json", "--boats", "20", "60", "--v-r", "6", "--intruder", "50", "2")
    assert rc == 0
    data = json.loads(out)
    assert [b["s_m"] for b in data["boats"]] == [20.0, 60.0]
    assert "not eq. 17" in data["law"]                       # k > 1: the exact eq. 7
    region = Region(cmd_example.REGION_XY, cmd_example.S_XY)
    w, _ = escape_margin(region, [20.0, 60.0], (50.0, 2.0), 6.0, 4.2)
    assert data["escape_margin_m"] == pytest.approx(w, abs=1e-12)


@pytest.mark.parametrize("argv, fragment", [
    (["--intruder", "500", "3"], "--intruder: (500, 3) m is not inside the water polygon R"),
    (["--boats", "50", "10"], "--boats: arc lengths must be in order from P1"),
    (["--boats", "-1"], "--boats: -1.0 m is not on S"),
    (["--v-r", "0"], "--v-r: speed must be finite and > 0"),
    (["--eps", "-2"], "--eps: must be finite and >= 0"),
    (["--delta", "-1"], "delta_m must be finite and >= 0"),
])
def test_bad_values_exit_2_with_one_line(capsys, argv, fragment):
    rc, out, err = run_cli(capsys, *argv)
    assert rc == 2 and out == ""
    assert fragment in err and err.count("\n") == 1
