"""The boat-side command line (`python -m mav_bridge`): the daemon and fence commands, with the same
one-line errors as the lab's (mav_bridge.cli.CommandParser) and no lab needed."""

from __future__ import annotations

import pathlib

import pytest

from mav_bridge.cli import COMMANDS, main

ROOT = pathlib.Path(__file__).resolve().parent.parent
SITE = ROOT / "configs" / "sydney-heads"


def test_boat_commands_are_the_daemon_and_the_fence():
    assert set(COMMANDS) == {"daemon", "fence"}
    assert all(mod.startswith("mav_bridge.") for mod, _ in COMMANDS.values())


@pytest.mark.parametrize("argv, phrase", [
    (["daemon", str(SITE), "--boat", "b1", "--clock-scale", "abc"], "argument --clock-scale: invalid float"),
    (["daemon", str(SITE), "--boat", "b1", "--log-level", "LOUD"], "invalid choice: 'LOUD'"),
    (["fence", "teleport", str(SITE), "--boat", "b1"], "invalid choice: 'teleport'"),
    (["fence", "check", str(SITE), "--boat", "b1", "--timeout", "soon"], "argument --timeout: invalid float"),
])
def test_bad_values_are_one_line_exit_2(capsys, argv, phrase):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "usage:" not in err and phrase in err, err


def test_unknown_command_is_one_line(capsys):
    assert main(["demo"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "choose from daemon, fence" in err


def test_fence_takes_a_bare_site_name_and_a_bad_connection_is_one_line(capsys):
    assert main(["fence", "check", "sydney-heads", "--boat", "b1", "--connect", "udpin://0.0.0.0:14540"]) == 2
    err = capsys.readouterr().err
    assert "--connect" in err and "MAVSDK's URL form" in err and len(err.strip().splitlines()) == 1


def test_fence_help_shows_defaults():
    from mav_bridge.cli import CommandParser
    import mav_bridge.cmd_fence as cmd

    p = CommandParser(prog="fence")
    cmd.add_arguments(p, "fence")
    sub = [a for a in p._actions if a.__class__.__name__ == "_SubParsersAction"][0]
    text = sub.choices["check"].format_help()
    assert "--timeout S" in text and "(default 10)" in text and "--connect CONN" in text


def test_daemon_and_mock_take_a_bare_site_name(tmp_path, monkeypatch):
    """`daemon sydney-heads` and `mock sydney-heads` find the shipped site, as demo does (issue 16);
    a file of that name here still wins."""
    from mav_bridge.config import load_team

    monkeypatch.chdir(tmp_path)
    cfg = load_team("sydney-heads")
    assert cfg.path == (ROOT / "configs" / "sydney-heads" / "team.toml").resolve()
    from sitl_mock.cli import add_arguments, build_world_config
    from mav_bridge.cli import CommandParser

    p = CommandParser(prog="mock")
    add_arguments(p, "mock")
    world = build_world_config(load_team("harbour-breakwater"), p.parse_args(["harbour-breakwater"]), {})
    assert len(world.boats) == 3
    (tmp_path / "sydney-heads").mkdir()
    import pytest as _pytest
    from mav_bridge.errors import ConfigError

    with _pytest.raises(ConfigError, match="team file does not exist"):
        load_team("sydney-heads")                   # the empty local folder is what was named
