"""`usv-intercept daemon TEAM_CONFIG --boat ID`: the guidance daemon of one boat.

Loads and checks the team file before any socket opens (errors exit 2 with one
line), then runs :class:`mav_bridge.daemon.app.Daemon` until SIGINT/SIGTERM.

Logging goes through a queue: the daemon's loggers (``mav_bridge``, and the
root logger for other libraries' records) hold a ``QueueHandler`` that formats each record and puts it on a bounded queue, and a
``QueueListener`` thread writes the lines to stderr. The event loop never writes
to a stream, so a stderr that nobody reads (a stalled journal, a full pipe) does
not stall the setpoint stream. When the queue is full the oldest line is dropped
(and the count is written once stderr takes lines again), so the newest lines,
the final ``event=exit`` among them, are kept. At exit the listener writes what
is queued before the process ends.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import logging.handlers
import queue
import sys

from .errors import UsageError

__all__ = ["add_arguments", "run", "setup_logging", "LOG_QUEUE_SIZE"]

#: log lines held while stderr does not take them (then the oldest are dropped)
LOG_QUEUE_SIZE = 10_000


def add_arguments(parser, command: str) -> None:
    parser.add_argument("team_config", metavar="TEAM_CONFIG", help="team file (team.toml next to site.geojson)")
    parser.add_argument("--boat", required=True, metavar="ID", help="the boat this daemon runs on ([[boat]] id)")
    parser.add_argument("--dry-run", action="store_true",
                        help="connect, read, compute and log the setpoints without sending any setpoint or command")
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"],
                        help="stderr log level (one structured line per event)")
    parser.add_argument("--accept-unsigned-ais", action="store_true",
                        help="with a signing key: also take unsigned AIS_VESSEL on the team link (an AIS gateway "
                             "that cannot sign; anyone on the radio could then inject an intruder)")
    parser.add_argument("--clock-scale", type=float, default=1.0, metavar="X",
                        help="simulation only: run every rate and timeout X times faster (match the mock's --speedup)")


class _DropOldestQueueHandler(logging.handlers.QueueHandler):
    """A ``QueueHandler`` that never blocks its caller: on a full queue it drops the oldest record."""

    def __init__(self, q: queue.Queue):
        super().__init__(q)
        self.dropped = 0                    # records dropped so far (read by the listener's handler)

    def enqueue(self, record: logging.LogRecord) -> None:
        while True:
            try:
                self.queue.put_nowait(record)
                return
            except queue.Full:
                try:
                    self.queue.get_nowait()
                    self.dropped += 1
                except queue.Empty:         # the listener took one meanwhile: room now
                    pass


class _StderrWriter(logging.StreamHandler):
    """The listener's handler: writes the formatted lines, first saying how many were dropped."""

    def __init__(self, source: _DropOldestQueueHandler, formatter: logging.Formatter):
        super().__init__(sys.stderr)
        self.setFormatter(logging.Formatter("%(message)s"))     # the QueueHandler formatted the line
        self._source = source
        self._event_format = formatter
        self._reported = 0

    def emit(self, record: logging.LogRecord) -> None:
        dropped = self._source.dropped
        if dropped != self._reported:
            note = logging.makeLogRecord({
                "name": record.name, "levelno": logging.WARNING, "levelname": "WARNING",
                "msg": "log lines dropped: stderr did not take them",
                "fields": {"event": "log_dropped", "count": dropped - self._reported}})
            self._reported = dropped
            super().emit(logging.makeLogRecord({"msg": self._event_format.format(note)}))
        super().emit(record)


class _Listener(logging.handlers.QueueListener):
    def enqueue_sentinel(self) -> None:
        # blocking: at exit, on a full queue, the sentinel waits for room (the loop has stopped)
        self.queue.put(self._sentinel)


def setup_logging(level: str) -> logging.handlers.QueueListener:
    """Route the ``mav_bridge`` loggers through a queue to stderr; returns the started listener
    (``stop()`` it at exit: it writes what is queued, then its thread ends)."""
    from .daemon.app import EventFormatter

    q: queue.Queue = queue.Queue(maxsize=LOG_QUEUE_SIZE)
    handler = _DropOldestQueueHandler(q)
    formatter = EventFormatter()
    handler.setFormatter(formatter)
    listener = _Listener(q, _StderrWriter(handler, formatter))
    ours = logging.getLogger("mav_bridge")
    ours.handlers[:] = [handler]
    ours.setLevel(getattr(logging, level))
    ours.propagate = False
    # other libraries' records (asyncio's among them) take the queue too: without a handler they
    # would reach logging's last resort, which writes to stderr in the caller's thread
    logging.getLogger().handlers[:] = [handler]
    listener.start()
    return listener


def run(args) -> int:
    from .config import load_team
    from .daemon.app import Clock, Daemon, decision_config, make_link, settings_from_team

    if not args.clock_scale > 0:
        raise UsageError(f"--clock-scale must be > 0 (got {args.clock_scale})")
    team = load_team(args.team_config)
    boats = {str(b.id): b for b in team.boats}
    if args.boat not in boats:
        raise UsageError(f"--boat {args.boat!r}: not in {args.team_config} (boats: {', '.join(boats)})")
    boat = boats[args.boat]
    listener = setup_logging(args.log_level)
    try:
        settings = dataclasses.replace(settings_from_team(team, boat), accept_unsigned_ais=args.accept_unsigned_ais)
        daemon = Daemon(settings, decision_config(team, boat), clock=Clock(args.clock_scale), make_link=make_link,
                        dry_run=args.dry_run)
        return asyncio.run(daemon.run())
    finally:
        listener.stop()
