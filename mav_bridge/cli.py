"""The boat-side command line: ``python -m mav_bridge COMMAND ...``.

What a companion computer needs runs from here without the lab (DESIGN sec. 1):
today the daemon. The full ``usv-intercept`` command (``lab.cli``) gathers these
commands with the lab's and dispatches through :func:`dispatch` too.

Each subcommand lives in its own module exposing ``add_arguments(parser, command)``
and ``run(args) -> int`` (``args.command`` names the subcommand); only the module
of the subcommand asked for is imported, so heavy parts load only when needed.
Configuration and usage errors print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys

from guidance import GuidanceError

from .errors import ConfigError, UsageError

__all__ = ["main", "dispatch", "COMMANDS", "DESCRIPTION", "CommandParser", "HelpFormatter"]

DESCRIPTION = "Guidance for a team of autonomous boats guarding a line against faster intruders."

#: subcommand -> (module, one-line help): the commands a boat runs
COMMANDS: dict[str, tuple[str, str]] = {
    "daemon": ("mav_bridge.cmd_daemon", "run the guidance daemon for one boat"),
    "fence": ("mav_bridge.cmd_fence", "upload, download or check the autopilot's geofence made from the site"),
}


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Help with each option's default, unless its text already names one.

    Descriptions and epilogs keep their line breaks. Nothing is added for switches, for ``None``
    defaults (the help says what happens then) or for positionals that must be given.
    """

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text.lower() or action.default in (None, False, argparse.SUPPRESS, [], ()):
            return text
        if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction,
                               argparse._HelpAction, argparse._VersionAction)):
            return text
        if not action.option_strings and action.nargs not in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            return text
        default = action.default
        if isinstance(default, (list, tuple)):
            default = ",".join(map(str, default))
        return f"{text} (default {str(default).replace('%', '%%')})"


class CommandParser(argparse.ArgumentParser):
    """The parser of every subcommand: a bad command-line value is one line (``prog: error: message``)
    with exit code 2, no usage block; ``--help`` shows defaults (:class:`HelpFormatter`). Sub-parsers
    made with ``add_subparsers`` are of this class too (argparse makes them of the parent's)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _top_parser(prog: str, available: dict[str, tuple[str, str]]) -> argparse.ArgumentParser:
    p = CommandParser(prog=prog, description=DESCRIPTION)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_) in available.items():
        sub.add_parser(name, help=help_, add_help=False)
    return p


def _available(commands: dict[str, tuple[str, str]]) -> dict[str, tuple[str, str]]:
    return {name: entry for name, entry in commands.items() if importlib.util.find_spec(entry[0]) is not None}


def dispatch(argv: list[str], commands: dict[str, tuple[str, str]], prog: str) -> int:
    """Run ``argv[0]`` of ``commands`` with the rest of ``argv``; the exit code."""
    available = _available(commands)
    if not argv or argv[0] not in available:
        top = _top_parser(prog, available)
        if not argv or argv[0] in ("-h", "--help"):
            top.print_help()
            return 0 if argv else 2
        print(f"{prog}: error: unknown command {argv[0]!r} (choose from {', '.join(available)})", file=sys.stderr)
        return 2
    name = argv[0]
    module = importlib.import_module(available[name][0])
    parser = CommandParser(prog=f"{prog} {name}", description=available[name][1])
    module.add_arguments(parser, name)
    args = parser.parse_args(argv[1:])
    args.command = name
    try:
        return int(module.run(args) or 0)
    except (ConfigError, UsageError, GuidanceError) as exc:
        print(f"{prog} {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:                       # `... | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def main(argv: list[str] | None = None) -> int:
    return dispatch(list(sys.argv[1:] if argv is None else argv), COMMANDS, "python -m mav_bridge")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
