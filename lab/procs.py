"""Child processes and loopback ports for supervisors (the demo, the fault campaign).

A supervisor starts the mock world and one daemon per boat exactly as a user
would by hand: separate processes that talk real MAVLink over loopback. This
module owns that lifecycle: free ports, start, watch, and stop every child
(SIGTERM, then SIGKILL after a grace period) so nothing survives the
supervisor, whatever way it ends.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["free_udp_ports", "Child", "ProcessGroup", "ChildFailed", "python_cmd", "sigterm_as_interrupt"]


class ChildFailed(RuntimeError):
    """A child process exited when it should not have; the message names it."""


def free_udp_ports(count: int, host: str = "127.0.0.1") -> list[int]:
    """``count`` distinct UDP ports that the OS reports free on ``host``.

    All sockets are held open until every port is chosen (so the OS cannot hand
    out the same port twice) and bound without SO_REUSEADDR (a reused port would
    bind silently and steal traffic: DESIGN sec. 7).
    """
    socks = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Within the block SIGTERM raises KeyboardInterrupt, so a supervisor stopped by ``kill`` (or
    systemd) stops its children the way Ctrl-C does. Yields a list that holds the signal numbers
    received (empty: none, or a real Ctrl-C)."""
    got: list[int] = []

    def _on_term(signum, frame):
        got.append(signum)
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, _on_term)
    try:
        yield got
    finally:
        signal.signal(signal.SIGTERM, old)


def python_cmd(*args: str) -> list[str]:
    """argv that runs ``usv-intercept ARGS`` with this interpreter.

    The daemon is started as a companion computer starts it (``python -m mav_bridge daemon``,
    the boat-side command line, without the lab); every other command through ``python -m lab``.
    """
    package = "mav_bridge" if args and args[0] == "daemon" else "lab"
    return [sys.executable, "-m", package, *args]


@dataclass
class Child:
    name: str
    argv: list[str]
    log_path: Path
    popen: subprocess.Popen
    expect_exit: bool = False

    def tail(self, lines: int = 5) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


@dataclass
class ProcessGroup:
    """Children of one run. Use as a context manager: every child is stopped on exit."""

    children: list[Child] = field(default_factory=list)

    def start(self, name: str, argv: list[str], log_path: Path, *, env=None, expect_exit=False) -> Child:
        log_path.parent.mkdir(parents=True, exist_ok=True)
        log = open(log_path, "wb")
        try:
            popen = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                env={**os.environ, **(env or {})},
                # own session: a Ctrl-C in the terminal reaches only the supervisor,
                # which then stops the children in order (daemons first).
                start_new_session=True,
            )
        finally:
            log.close()
        child = Child(name, argv, log_path, popen, expect_exit)
        self.children.append(child)
        return child

    def check(self) -> None:
        """Raise ChildFailed naming the first child that exited unexpectedly."""
        for c in self.children:
            rc = c.popen.poll()
            if rc is not None and not c.expect_exit:
                raise ChildFailed(
                    f"{c.name} exited with code {rc}; last lines of {c.log_path}:\n{c.tail()}"
                )

    def stop(self, children=None, *, grace_s: float = 2.0) -> dict[str, int]:
        """SIGTERM each child, wait up to ``grace_s``, SIGKILL what is left. Returns exit codes."""
        targets = list(self.children if children is None else children)
        for c in targets:
            if c.popen.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    c.popen.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        codes = {}
        for c in targets:
            try:
                codes[c.name] = c.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    c.popen.kill()
                codes[c.name] = c.popen.wait()
        return codes

    def __enter__(self) -> "ProcessGroup":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
