"""The lab's command line as a new user meets it (issue 16, point 4).

Bare site names resolve under configs/ for every command that takes a site;
``--version``; a bad value is one line with exit 2, checked before any folder
or process is made; --help shows defaults and unit-named placeholders; one
meaning per flag name across commands; the demo's status line explained; the
demo skips a comparison law its site refuses, with one line saying why.
Everything runs in-process and starts no child process.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import json
import tomllib
from pathlib import Path

import pytest

from mav_bridge.cli import CommandParser
from lab.cli import COMMANDS, main

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"

#: the lab's commands, as (command, sub-action or None)
LAB = [("example", None), ("check", None), ("simulate", None), ("site", "show"), ("demo", None),
       ("study", "multi"), ("study", "scenario"), ("faults", None)]


def _parser(command: str) -> argparse.ArgumentParser:
    """The parser ``mav_bridge.cli.dispatch`` builds for ``command`` (the same two calls)."""
    module = importlib.import_module(COMMANDS[command][0])
    parser = CommandParser(prog=f"usv-intercept {command}", description=COMMANDS[command][1])
    module.add_arguments(parser, command)
    return parser


def _sub(parser, action):
    if action is None:
        return parser
    (subs,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return subs.choices[action]


def _options(command, action):
    p = _sub(_parser(command), action)
    return p, [a for a in p._actions if a.option_strings and not isinstance(a, argparse._HelpAction)]


def _one_line_exit_2(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "usage:" not in err
    return lines[0]


# -- bad values: one line, exit 2, nothing made ---------------------------------------------

@pytest.mark.parametrize("argv, phrase", [
    (["demo", "--attacker", "bogus"], "invalid choice: 'bogus' (choose from 'straight', 'greedy'"),
    (["demo", "--speedup", "abc"], "argument --speedup: not a number: 'abc'"),
    (["demo", "--speedup", "1000"], "must be between 0.1 and 100"),
    (["demo", "--law", "sign"], "invalid choice: 'sign'"),
    (["demo", "--t-max", "-5"], "argument --t-max: must be > 0"),
])
def test_demo_bad_value_is_one_line_exit_2_before_any_folder(argv, phrase, tmp_path, capsys):
    out = tmp_path / "report"
    line = _one_line_exit_2(capsys, [*argv, "--out", str(out)])
    assert line.startswith("usv-intercept demo: error: ") and phrase in line, line
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, prog", [
    (["study", "multi", "--rules", "paper22,nope"], "usv-intercept study multi"),
    (["study", "multi", "--attackers", "greedy,foo"], "usv-intercept study multi"),
    (["study", "multi", "--m", "two"], "usv-intercept study multi"),
    (["study", "scenario", "x.toml", "--rule", "x"], "usv-intercept study scenario"),
    (["simulate", "x.toml", "--attacker", "bogus"], "usv-intercept simulate"),
    (["faults", "--speedup", "abc"], "usv-intercept faults"),
    (["example", "--v-r", "fast"], "usv-intercept example"),
    (["site", "show"], "usv-intercept site show"),
    (["site", "draw", "x"], "usv-intercept site"),
])
def test_every_lab_command_errors_in_one_line(argv, prog, capsys):
    line = _one_line_exit_2(capsys, argv)
    assert line.startswith(f"{prog}: error: "), line


def test_unknown_command_is_one_line(capsys):
    assert main(["bogus"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown command 'bogus'" in err[0] and "demo" in err[0]


def test_faults_bad_part_is_one_line_before_any_folder(tmp_path, capsys):
    out = tmp_path / "faults"
    assert main(["faults", "--only", "soka", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--only 'soka'" in err[0] and "parts: fuzz, mutations, signing, soak" in err[0]
    assert not out.exists()


# -- --version --------------------------------------------------------------------------------

def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"usv-intercept {importlib.metadata.version('usv-intercept')}\n"
    assert main(["--help"]) == 0
    assert "--version" in capsys.readouterr().out


# -- bare site names --------------------------------------------------------------------------

def test_site_show_takes_a_bare_name(capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)                      # nothing called sydney-heads here
    assert main(["site", "show", "sydney-heads", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert Path(s["folder"]) == CONFIGS / "sydney-heads" and s["team"]["n"] == 5


def test_site_show_unknown_name_names_configs(capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    assert main(["site", "show", "nowhere"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such file or folder" in err[0] and str(CONFIGS) in err[0]


def test_faults_takes_a_bare_name(capsys, monkeypatch, tmp_path):
    """The site resolves (its boats name the cells listed), then the bad --only stops it: no run."""
    monkeypatch.chdir(tmp_path)
    assert main(["faults", "harbour-breakwater", "--only", "soka"]) == 2
    err = capsys.readouterr().err
    assert "daemon h2 killed" in err and list(tmp_path.iterdir()) == []
    assert main(["faults", "nowhere"]) == 2
    assert "no team.toml in nowhere or" in capsys.readouterr().err


def test_study_sites_take_a_bare_name(monkeypatch, tmp_path):
    from lab.cmd_study import _site
    from mav_bridge.config import load_team

    monkeypatch.chdir(tmp_path)
    name, region, v_r, v_i = _site("harbour-breakwater")
    cfg = load_team(CONFIGS / "harbour-breakwater")
    assert name == "harbour-breakwater" and (v_r, v_i) == (8.0, 12.0)
    assert region.boundary.length_m == pytest.approx(cfg.site.length_m)


# -- help: defaults, placeholders, choices, one meaning per flag ------------------------------

@pytest.mark.parametrize("command, action", LAB)
def test_help_shows_defaults_and_placeholders(command, action):
    parser, options = _options(command, action)
    text = parser.format_help()
    assert "usage:" in text
    for a in options:
        if a.nargs == 0:
            continue
        flag = a.option_strings[-1]
        # a value-taking option names its value by hand (X, S, DIR...) or lists its choices, never
        # argparse's DEST placeholder (--speedup SPEEDUP)
        assert a.metavar is not None or a.choices is not None, f"{command} {flag}: argparse's placeholder"
        if a.choices is not None:
            assert all(str(c) in text for c in a.choices), f"{command} {flag}: choices not listed"
        shown_help = parser._get_formatter()._expand_help(a)
        if a.default not in (None, False):
            assert "default" in shown_help.lower(), f"{command} {flag}: default {a.default!r} not shown"
    for line in text.splitlines():
        assert "(default None)" not in line and "(default False)" not in line


def test_demo_help_names_units_defaults_and_the_status_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for phrase in ("--speedup X", "--t-max S", "--out DIR", "--no-compare",
                   "{straight,greedy,slide,feint,random,reverse,jink,turn-slide}", "(default certified)", "(default sydney-heads)",
                   "* = armed", "intruder to S", "wall, sim"):
        assert phrase in text, phrase
    assert "--only" not in text and "SPEEDUP" not in text and "T_MAX" not in text


def test_one_meaning_per_flag_name():
    """A flag name is a switch in every lab command or takes a value in every one; --only is faults'."""
    kinds: dict[str, set] = {}
    for command, action in LAB:
        for a in _options(command, action)[1]:
            for flag in a.option_strings:
                kinds.setdefault(flag, set()).add((a.nargs == 0, type(a).__name__))
                if flag == "--only":
                    assert command == "faults" and a.metavar == "PART"
    mixed = {flag: k for flag, k in kinds.items() if len({switch for switch, _ in k}) > 1}
    assert not mixed, mixed


# -- the demo's plan: a law the site refuses ------------------------------------------------

def _site_cfg(name):
    from mav_bridge.config import load_team

    path = CONFIGS / name / "team.toml"
    with open(path, "rb") as f:
        return tomllib.load(f), load_team(path)


def test_demo_skips_the_comparison_law_the_site_refuses():
    from lab.cmd_demo import plan_laws

    base, cfg = _site_cfg("harbour-breakwater")
    laws, skipped = plan_laws(base, cfg, "certified", True)
    assert laws == ["certified"]
    (line,) = skipped
    assert line.startswith("comparison with the paper law skipped: ")
    assert "non-convex" in line and "allow_nonconvex" in line and "\n" not in line
    assert plan_laws(base, cfg, "certified", False) == (["certified"], [])
    # allowed by the team file: the comparison runs
    base["team"]["allow_nonconvex"] = True
    assert plan_laws(base, cfg, "certified", True) == (["certified", "paper"], [])


def test_demo_runs_both_laws_where_the_site_allows_them():
    from lab.cmd_demo import plan_laws

    base, cfg = _site_cfg("sydney-heads")
    assert plan_laws(base, cfg, "certified", True) == (["certified", "paper"], [])
    assert plan_laws(base, cfg, "paper", True) == (["paper", "certified"], [])


def test_demo_law_the_site_refuses_is_one_line_exit_2(tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["demo", "harbour-breakwater", "--law", "paper", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--law paper: the site's team file refuses it" in err[0]
    assert not out.exists()
