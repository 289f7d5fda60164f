"""Hostile MAVLink input: frame generators and drivers for the daemon's and the mock's input paths.

One module because the frame catalogue and both drivers are one measurement: the drivers
count what each category of the catalogue did to their consumer.

A field team trusts the daemon only if it has seen it survive bad input
(DESIGN sec. 5, hostile input). This module makes the bad input and measures what
the two MAVLink consumers of the project do with it:

- :class:`FrameFactory` (seeded) builds MAVLink 1 and 2 datagrams in
  :data:`CATEGORIES`: pure noise, valid headers with garbage payloads (right
  length and CRC, so the bytes reach the message handlers), well-formed
  messages with extreme field values (NaN, +-inf, 1e38, integer limits), wrong
  CRCs, truncated frames, huge or inconsistent lengths, bad incompat flags,
  unknown message ids, wrong source or target system ids, bad signatures,
  replayed signed frames (old timestamp), and several of these glued in one
  datagram.
- :func:`fuzz_daemon` runs the daemon's real loop (``mav_bridge.daemon.app.Daemon``)
  against the real mock autopilot (``sitl_mock.autopilot``, on loopback UDP,
  clocks sped up together) and pushes frames into the daemon's two input
  parsers (the ``datagram_received`` of the protocol objects its own UDP
  transports deliver to: the exact input path) at a fixed rate, while timing every frame and
  recording, at the autopilot, the arrival of every setpoint: the setpoint
  periods before, during and after the fuzz.
- :func:`fuzz_mock` pushes frames into the sans-IO mock autopilot
  (``Autopilot.receive``, what its UDP endpoint calls), ArduPilot and PX4
  flavours, one of them enforcing signing, stepping its physics and streams in
  between (``Autopilot.update``, what the world calls), and catches whatever
  escapes.
- :func:`run_fuzz` does both and returns one JSON-ready dict (the entry point of
  ``usv-intercept faults``); ``python -m lab.fuzz --frames N --seed S``
  prints it.

Counted as a crash: an exception that escapes ``Autopilot.receive`` /
``Autopilot.update`` or the daemon's datagram protocol (``MavLink.feed``). Counted as a contained exception: one
the daemon caught and logged with a traceback (its handler, decision step or
control tick guard): the stream goes on, but a bug was hit. A frame is
"rejected" when the receiver decoded no message from it.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import faulthandler
import json
import logging
import math
import random
import statistics
import struct
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["CATEGORIES", "FrameFactory", "fuzz_daemon", "fuzz_mock", "run_fuzz", "period_stats", "main"]

#: every kind of frame the factory makes (see FrameFactory)
CATEGORIES = ("noise", "garbage_payload", "field_extremes", "bad_crc", "truncated", "huge_length",
              "short_length", "bad_incompat", "unknown_msgid", "v1", "wrong_sysid", "bad_signature",
              "replayed", "concatenated")

_V1, _V2 = 0xFE, 0xFD
_SIGNED = 0x01
_SIGN_EPOCH_S = 1420070400

#: messages our two consumers handle (drawn more often than the rest of the dialect)
_HANDLED = (
    "HEARTBEAT", "GLOBAL_POSITION_INT", "AIS_VESSEL", "COMMAND_LONG", "COMMAND_INT", "COMMAND_ACK",
    "SET_POSITION_TARGET_GLOBAL_INT", "SET_POSITION_TARGET_LOCAL_NED", "SET_MODE", "PARAM_SET",
    "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "MISSION_REQUEST_LIST", "SET_GPS_GLOBAL_ORIGIN",
    "TIMESYNC", "PING", "STATUSTEXT", "RADIO_STATUS", "NAMED_VALUE_FLOAT",
)
_CLASSES = {cls.msgname: cls for cls in mavlink2.mavlink_map.values()}
_HANDLED_CLASSES = tuple(_CLASSES[n] for n in _HANDLED if n in _CLASSES)
_ALL_CLASSES = tuple(sorted(_CLASSES.values(), key=lambda c: c.id))

_INT_RANGES = {
    "int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-2**15, 2**15 - 1),
    "uint16_t": (0, 2**16 - 1), "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1), "uint8_t_mavlink_version": (0, 255),
}
#: values that steer a message into the handlers' interesting branches (a fuzzing dictionary)
_DICTIONARY = {
    "type_mask": (0x0DC7, 0x0DF8, 0x09C7, 0x05C7, 0x0FC7, 0x0DFF, 0x0C00, 0x0E38),
    "command": (400, 176, 511, 512, 520, 20, 178, 179, 246, 21, 22, 183, 300),
    "coordinate_frame": (0, 1, 3, 5, 6, 7, 8, 9, 10, 11),
    "base_mode": (0, 1, 81, 129, 209, 217),
    "custom_mode": (0, 4, 5, 10, 11, 15, 0x10000, 0x60000, 0x3040000, 0x4040000, 0x5040000),
    "type": (6, 11, 18, 1, 2),
    "flags": (0, 0x7F, 0xFFFF),
    "param_id": (b"WP_SPEED", b"GUID_TIMEOUT", b"COM_OF_LOSS_T", b"RO_SPEED_LIM", b"SYSID_THISMAV",
                 b"CRUISE_SPEED"),
    "param1": (0.0, 1.0, 33.0, 0.0, 242.0), "param2": (4.0, 6.0, 15.0, 100000.0, -1.0, 21196.0),
    "param3": (0.0, 3.0, 4.0, 5.0),
}
_FLOATS = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45, -0.0, 0.0, 1e30, -1e30, 1.0, -1.0)


def _x25(data: bytes) -> int:
    return mavlink2.x25crc(data).crc


def _pack_v2(msgid: int, payload: bytes, *, seq: int, src: tuple[int, int], crc_extra: int,
             incompat: int = 0, compat: int = 0, length: int | None = None, signature: bytes = b"",
             key: bytes | None = None) -> bytes:
    """A MAVLink 2 frame; ``length`` overrides the header's length byte; ``key`` signs it."""
    hdr = struct.pack("<BBBBBBBHB", _V2, len(payload) if length is None else length, incompat, compat,
                      seq & 0xFF, src[0] & 0xFF, src[1] & 0xFF, msgid & 0xFFFF, (msgid >> 16) & 0xFF)
    crc = _x25(hdr[1:] + payload + bytes([crc_extra]))
    frame = hdr + payload + struct.pack("<H", crc)
    if key is not None:
        import hashlib
        link_id, ts = signature[0], int.from_bytes(signature[1:7], "little")
        head = frame + bytes([link_id]) + ts.to_bytes(6, "little")
        return head + hashlib.sha256(key + head).digest()[:6]
    return frame + signature


def _pack_v1(msgid: int, payload: bytes, *, seq: int, src: tuple[int, int], crc_extra: int) -> bytes:
    hdr = struct.pack("<BBBBBB", _V1, len(payload), seq & 0xFF, src[0] & 0xFF, src[1] & 0xFF, msgid & 0xFF)
    crc = _x25(hdr[1:] + payload + bytes([crc_extra]))
    return hdr + payload + struct.pack("<H", crc)


class FrameFactory:
    """Seeded generator of hostile MAVLink datagrams.

    Parameters
    ----------
    seed : int
    trusted : sequence of (sysid, compid)
        Identities the receiver believes (the autopilot, team-mates, the AIS
        source): frames of the payload categories claim one of them half the
        time, so garbage reaches the handlers that act on it.
    targets : sequence of int
        System ids the receiver answers to (target_system of commands and setpoints).
    key : bytes or None
        The receiver's signing key: ``replayed`` frames are signed with it (an
        old, already used timestamp), ``bad_signature`` frames use a wrong one.
    categories : sequence of str
        The categories :meth:`frames` draws from (default: all).
    now_unix_s : float, optional
        Wall time the signing timestamps are made from (default: now).
    exclude : iterable of (msgname, (sysid, compid))
        Messages never forged from a trusted identity. The daemon's live fuzz
        excludes the autopilot's HEARTBEAT: on an unsigned link a forged mode
        change is indistinguishable from the operator's, and the daemon must
        obey it (signing is what refuses it: tests/test_signing_team.py).
    """

    def __init__(self, seed: int, *, trusted=((1, 1),), targets=(1,), key: bytes | None = None,
                 exclude=(), categories=CATEGORIES, now_unix_s: float | None = None):
        bad = sorted(set(categories) - set(CATEGORIES))
        if bad or not categories:
            raise ValueError(f"unknown fuzz categories {bad} (known: {', '.join(CATEGORIES)})")
        self.categories = tuple(categories)
        self.rng = random.Random(seed)
        self.trusted = tuple(tuple(t) for t in trusted)
        self.targets = tuple(targets)
        self.key = key
        self.exclude = {(n, tuple(i)) for n, i in exclude}
        self._seq = 0
        self._replay_pool: list[bytes] = []
        #: signing timestamps are relative to this wall time (fixed: same seed, same bytes)
        self.now_ts = int(((time.time() if now_unix_s is None else now_unix_s) - _SIGN_EPOCH_S) * 100_000)
        self._old_ts = self.now_ts - 10_000_000                                     # 100 s ago

    # -- helpers -------------------------------------------------------------------
    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    def _src(self, trusted_p: float = 0.5) -> tuple[int, int]:
        r = self.rng
        if self.trusted and r.random() < trusted_p:
            return r.choice(self.trusted)
        return (r.randrange(256), r.randrange(256))

    def _cls(self):
        r = self.rng
        return r.choice(_HANDLED_CLASSES) if r.random() < 0.6 else r.choice(_ALL_CLASSES)

    def _payload_len(self, cls) -> int:
        full = cls.unpacker.size
        r = self.rng.random()
        if r < 0.6:
            return full
        if r < 0.9:
            return self.rng.randrange(1, full + 1)            # MAVLink 2 trims trailing zeros
        return self.rng.randrange(full, 256)                   # longer than the message

    def _value(self, ftype: str, n: int):
        r = self.rng
        if ftype == "char":
            return bytes(r.randrange(256) for _ in range(max(n, 1)))
        if ftype in ("float", "double"):
            one = (lambda: r.choice(_FLOATS) if r.random() < 0.7 else r.uniform(-1e6, 1e6))
        else:
            lo, hi = _INT_RANGES[ftype]
            one = (lambda: r.choice((lo, hi, 0, 1, -1 if lo < 0 else hi - 1)) if r.random() < 0.7
                   else r.randint(lo, hi))
        return [one() for _ in range(n)] if n else one()

    def _extreme_message(self, cls, src):
        """A well-formed message of ``cls`` with extreme values (targets mostly ours)."""
        args = []
        for i, (name, ftype) in enumerate(zip(cls.fieldnames, cls.fieldtypes)):
            n = cls.array_lengths[cls.orders[i]]        # array_lengths is in wire order
            if name in ("target_system",) and self.rng.random() < 0.8:
                args.append(self.rng.choice(self.targets + (0,)))
            elif name == "target_component" and self.rng.random() < 0.8:
                args.append(self.rng.choice((0, 1)))
            elif name in _DICTIONARY and (n == 0 or ftype == "char") and self.rng.random() < 0.5:
                args.append(self.rng.choice(_DICTIONARY[name]))
            else:
                args.append(self._value(ftype, n))
        mav = mavlink2.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
        mav.seq = self._next_seq()
        try:
            return cls(*args).pack(mav)
        except (struct.error, TypeError, ValueError):      # a dictionary value of the wrong type
            payload = bytes(self.rng.randrange(256) for _ in range(cls.unpacker.size))
            return _pack_v2(cls.id, payload, seq=self._next_seq(), src=src, crc_extra=cls.crc_extra)

    def _valid(self, *, trusted_p=0.5) -> bytes:
        """A valid (CRC-correct) frame: garbage payload or extreme values."""
        return self._garbage_payload(trusted_p) if self.rng.random() < 0.5 else self._field_extremes(trusted_p)

    def _pick(self, trusted_p):
        for _ in range(20):
            cls, src = self._cls(), self._src(trusted_p)
            if (cls.msgname, src) not in self.exclude:
                return cls, src
        return _CLASSES["PING"], (self.rng.randrange(256), 0)

    # -- categories ----------------------------------------------------------------
    def _noise(self) -> bytes:
        r = self.rng
        data = bytes(r.randrange(256) for _ in range(r.randrange(1, 300)))
        if r.random() < 0.5:
            data = bytes([r.choice((_V1, _V2))]) + data
        return data

    def _garbage_payload(self, trusted_p=0.5) -> bytes:
        cls, src = self._pick(trusted_p)
        payload = bytes(self.rng.randrange(256) for _ in range(self._payload_len(cls)))
        return _pack_v2(cls.id, payload, seq=self._next_seq(), src=src, crc_extra=cls.crc_extra)

    def _field_extremes(self, trusted_p=0.5) -> bytes:
        cls, src = self._pick(trusted_p)
        return self._extreme_message(cls, src)

    def _bad_crc(self) -> bytes:
        f = bytearray(self._valid())
        pos = len(f) - 1 - self.rng.randrange(2)
        f[pos] ^= self.rng.randrange(1, 256)
        return bytes(f)

    def _truncated(self) -> bytes:
        f = self._valid()
        return f[: self.rng.randrange(1, len(f))]

    def _huge_length(self) -> bytes:
        r = self.rng
        body = bytes(r.randrange(256) for _ in range(r.randrange(0, 40)))
        if r.random() < 0.5:
            return bytes([_V2, r.randrange(200, 256)]) + body
        return bytes([_V1, r.randrange(200, 256)]) + body

    def _short_length(self) -> bytes:
        f = bytearray(self._valid())
        if f[1] > 0:
            f[1] = self.rng.randrange(0, f[1])
        return bytes(f)

    def _bad_incompat(self) -> bytes:
        f = bytearray(self._valid())
        f[2] = self.rng.randrange(2, 256)
        return bytes(f)

    def _unknown_msgid(self) -> bytes:
        r = self.rng
        while True:
            mid = r.randrange(1 << 24)
            if mid not in mavlink2.mavlink_map:
                break
        payload = bytes(r.randrange(256) for _ in range(r.randrange(0, 256)))
        return _pack_v2(mid, payload, seq=self._next_seq(), src=self._src(), crc_extra=r.randrange(256))

    def _v1(self) -> bytes:
        cls = self.rng.choice([c for c in _HANDLED_CLASSES if c.id < 256])
        src = self._src()
        n = cls.unpacker.size if self.rng.random() < 0.7 else self.rng.randrange(0, 256)
        payload = bytes(self.rng.randrange(256) for _ in range(n))
        return _pack_v1(cls.id, payload, seq=self._next_seq(), src=src, crc_extra=cls.crc_extra)

    def _wrong_sysid(self) -> bytes:
        """A sensible command or setpoint from a stranger, or addressed to another system."""
        r = self.rng
        ours = set(self.targets)
        other = r.choice([s for s in range(1, 256) if s not in ours])
        stranger = (r.choice([s for s in range(1, 256) if (s, 1) not in self.trusted]), r.randrange(256))
        mav = mavlink2.MAVLink(None, srcSystem=stranger[0], srcComponent=stranger[1])
        tgt = other if r.random() < 0.5 else r.choice(self.targets)
        kind = r.randrange(5)
        if kind == 0:
            m = mav.set_position_target_global_int_encode(0, tgt, 1, 5, 0x0DC7, 0, 0, 0, -9.0, 3.0, 0,
                                                          0, 0, 0, 0, 0)
        elif kind == 1:
            m = mav.command_long_encode(tgt, 1, 176, 0, 1.0, 4.0, 0, 0, 0, 0, 0)
        elif kind == 2:
            m = mav.command_long_encode(tgt, 1, 400, 0, 0.0, 21196.0, 0, 0, 0, 0, 0)     # force disarm
        elif kind == 3:
            m = mav.heartbeat_encode(r.choice((6, 11, 18)), 3, 129, 4, 4)
        else:
            m = mav.global_position_int_encode(0, -338300000, 1513000000, 0, 0, 0, 0, 0, 0)
        mav.seq = self._next_seq()
        return m.pack(mav)

    def _bad_signature(self) -> bytes:
        r = self.rng
        cls, src = self._pick(0.7)
        payload = bytes(r.randrange(256) for _ in range(cls.unpacker.size))
        ts = self.now_ts + r.randrange(-10**6, 10**6)
        if r.random() < 0.3:
            ts = r.choice((0, (1 << 48) - 1, r.randrange(1 << 48)))
        sig = bytes([r.randrange(256)]) + ts.to_bytes(6, "little")
        if r.random() < 0.5:                           # signed with a wrong key
            wrong = bytes(r.randrange(256) for _ in range(32))
            return _pack_v2(cls.id, payload, seq=self._next_seq(), src=src, crc_extra=cls.crc_extra,
                            incompat=_SIGNED, signature=sig, key=wrong)
        return _pack_v2(cls.id, payload, seq=self._next_seq(), src=src, crc_extra=cls.crc_extra,
                        incompat=_SIGNED, signature=sig + bytes(r.randrange(256) for _ in range(6)))

    def _replayed(self) -> bytes:
        """A frame correctly signed with the receiver's key, sent again (or with an old timestamp)."""
        r = self.rng
        if self._replay_pool and r.random() < 0.7:
            return r.choice(self._replay_pool)
        key = self.key or bytes(32)
        cls, src = self._pick(0.9)
        payload = bytes(r.randrange(256) for _ in range(cls.unpacker.size))
        self._old_ts += 1
        sig = bytes([r.randrange(3)]) + self._old_ts.to_bytes(6, "little")
        f = _pack_v2(cls.id, payload, seq=self._next_seq(), src=src, crc_extra=cls.crc_extra,
                     incompat=_SIGNED, signature=sig, key=key)
        if len(self._replay_pool) < 64:
            self._replay_pool.append(f)
        return f

    def _concatenated(self) -> bytes:
        r = self.rng
        parts = [getattr(self, "_" + r.choice(CATEGORIES[:-1]))() for _ in range(r.randrange(2, 5))]
        return b"".join(parts)

    def frame(self, category: str) -> bytes:
        """One datagram of ``category`` (one of :data:`CATEGORIES`)."""
        if category not in CATEGORIES:
            raise ValueError(f"unknown fuzz category {category!r} (known: {', '.join(CATEGORIES)})")
        return getattr(self, "_" + category)()

    def frames(self, n: int):
        """``n`` (category, datagram) pairs, categories in a seeded round-robin shuffle.

        Frames that reach the handlers (``field_extremes`` three times, ``garbage_payload``
        twice) are drawn more often than the rest.
        """
        order = list(self.categories)
        order += [c for c in ("field_extremes", "field_extremes", "garbage_payload") if c in self.categories]
        for i in range(n):
            if i % len(order) == 0:
                self.rng.shuffle(order)
            cat = order[i % len(order)]
            yield cat, self.frame(cat)


# ------------------------------------------------------------------------------------------
# statistics
# ------------------------------------------------------------------------------------------

def period_stats(times_s, nominal_s: float) -> dict:
    """Intervals between consecutive arrival times: count, median, p99, max, and gaps.

    ``gaps`` counts intervals longer than 1.5 nominal periods (a setpoint
    missing), ``missed`` the periods missing in them.
    """
    t = sorted(times_s)
    iv = [b - a for a, b in zip(t, t[1:])]
    if not iv:
        return {"setpoints": len(t), "intervals": 0}
    s = sorted(iv)
    gaps = [x for x in iv if x > 1.5 * nominal_s]
    return {"setpoints": len(t), "intervals": len(iv), "nominal_s": nominal_s,
            "median_s": statistics.median(s), "p99_s": s[min(len(s) - 1, int(0.99 * len(s)))],
            "max_s": s[-1], "min_s": s[0], "gaps": len(gaps),
            "missed": int(sum(round(x / nominal_s) - 1 for x in gaps))}


def _time_stats(durations) -> dict:
    if not durations:
        return {"max_frame_s": 0.0, "p99_frame_s": 0.0, "mean_frame_s": 0.0}
    s = sorted(durations)
    return {"max_frame_s": s[-1], "p99_frame_s": s[min(len(s) - 1, int(0.99 * len(s)))],
            "mean_frame_s": sum(s) / len(s)}


class _Watchdog:
    """Dump every thread's stack and exit if one frame takes longer than ``hang_s`` (a hang)."""

    def __init__(self, hang_s: float):
        self.hang_s = hang_s

    def arm(self):
        if self.hang_s > 0:
            faulthandler.dump_traceback_later(self.hang_s, exit=True)

    def disarm(self):
        if self.hang_s > 0:
            faulthandler.cancel_dump_traceback_later()


class _ExcCounter(logging.Handler):
    """Counts log records that carry a traceback (exceptions the daemon caught and logged)."""

    def __init__(self):
        super().__init__(logging.ERROR)
        self.count = 0
        self.samples: Counter = Counter()

    def emit(self, record):
        if record.exc_info:
            self.count += 1
            et, ev, tb = record.exc_info
            where = traceback.extract_tb(tb)[-1] if tb is not None else None
            at = f" at {Path(where.filename).name}:{where.lineno} {where.name}" if where else ""
            self.samples[f"{record.getMessage()}: {et.__name__}: {str(ev)[:120]}{at}"] += 1


def _crash_key(exc: BaseException, where: str) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    last = tb[-1] if tb else None
    at = f" at {Path(last.filename).name}:{last.lineno} {last.name}" if last else ""
    return f"{where}: {type(exc).__name__}: {str(exc)[:120]}{at}"


# ------------------------------------------------------------------------------------------
# (b) the mock autopilot (sans-IO)
# ------------------------------------------------------------------------------------------

def fuzz_mock(frames: int, seed: int, *, step_every: int = 20, dt_s: float = 0.05,
              key: bytes | None = None, hang_s: float = 30.0, categories=CATEGORIES) -> dict:
    """Push ``frames`` hostile datagrams into ``sitl_mock.autopilot.Autopilot.receive``.

    Three autopilots share the frames in turn: ArduPilot and PX4 flavours
    without signing (garbage reaches every handler) and an ArduPilot one that
    enforces signing with ``key``. Each starts armed in its guided mode (a
    GCS arms it); every ``step_every`` frames the simulated clock advances
    ``dt_s`` and each autopilot's ``update`` runs (physics, timeouts, streams),
    and a GCS puts it back in its guided mode. An exception escaping ``receive``
    or ``update`` is a crash: it is recorded (type, message, where, the frame
    in hex) and that autopilot is rebuilt, so one bug does not hide the rest.
    """
    from sitl_mock.autopilot import Autopilot, AutopilotConfig
    from sitl_mock.clock import ManualClock
    from sitl_mock.dynamics import BoatState
    from sitl_mock.mav import Codec

    key = key if key is not None else bytes(range(32))
    clock = ManualClock()
    gcs = Codec(255, 190)
    gcs_signed = Codec(255, 190, key=key)
    specs = [("ardupilot", None), ("px4", None), ("ardupilot", key)]

    def build(flavour, k):
        ap = Autopilot(AutopilotConfig(sysid=1, flavour=flavour, gps_lock_s=0.0, signing_key=k),
                       BoatState.at(-33.83, 151.30, 0.0), clock)
        engage(ap, flavour, k)
        return ap

    def engage(ap, flavour, k):
        c = gcs_signed if k is not None else gcs
        ml = mavlink2
        ap.receive(c.encode(ml.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)))
        if flavour == "px4":        # stream first, then OFFBOARD
            ap.receive(c.encode(ml.MAVLink_set_position_target_global_int_message(
                0, 1, 1, 5, 0x0DC7, 0, 0, 0, 1.0, 0.0, 0, 0, 0, 0, 0, 0)))
            ap.receive(c.encode(ml.MAVLink_command_long_message(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)))
        else:
            ap.receive(c.encode(ml.MAVLink_command_long_message(1, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0)))

    aps = [build(f, k) for f, k in specs]
    factory = FrameFactory(seed, trusted=((255, 190), (1, 191), (255, 0)), targets=(1,), key=key,
                           categories=categories)
    per_cat = {c: Counter() for c in CATEGORIES}
    crashes: Counter = Counter()
    crash_frames: dict[str, str] = {}
    durations: list[float] = []
    recent: list[tuple[str, bytes]] = []
    refused_signing = 0
    dog = _Watchdog(hang_s)
    t_start = time.perf_counter()
    dog.arm()
    try:
        for i, (cat, data) in enumerate(factory.frames(frames)):
            j = i % len(aps)
            ap = aps[j]
            before = ap.counters["messages_in"]
            before_ref = ap.counters["refused_unsigned"] + ap.counters["refused_bad_signature"]
            t0 = time.perf_counter()
            try:
                ap.receive(data)
            except Exception as exc:    # noqa: BLE001 - that is what we count
                k = _crash_key(exc, f"Autopilot.receive ({specs[j][0]}{', signed' if specs[j][1] else ''})")
                crashes[k] += 1
                crash_frames.setdefault(k, data.hex())
                per_cat[cat]["crashes"] += 1
                aps[j] = build(*specs[j])
            durations.append(time.perf_counter() - t0)
            per_cat[cat]["frames"] += 1
            got = aps[j].counters["messages_in"] - before if aps[j] is ap else 0
            per_cat[cat]["decoded_messages"] += got
            if got == 0:
                per_cat[cat]["rejected"] += 1
            refused_signing += (ap.counters["refused_unsigned"] + ap.counters["refused_bad_signature"]
                                - before_ref)
            recent.append((cat, data))
            if (i + 1) % step_every == 0:
                clock.advance(dt_s)
                for j2, ap2 in enumerate(aps):
                    try:
                        ap2.update(dt_s)
                        engage(ap2, *specs[j2])
                    except Exception as exc:    # noqa: BLE001
                        k = _crash_key(exc, f"Autopilot.update ({specs[j2][0]}"
                                            f"{', signed' if specs[j2][1] else ''})")
                        crashes[k] += 1
                        cats = sorted({c for c, _ in recent[j2::len(aps)]})
                        crash_frames.setdefault(k, "after frames of " + ", ".join(cats) + ": "
                                                + " | ".join(d.hex() for c, d in recent[j2::len(aps)]
                                                             if c in ("field_extremes", "garbage_payload",
                                                                      "concatenated"))[:2000])
                        aps[j2] = build(*specs[j2])
                recent.clear()
                dog.arm()
    finally:
        dog.disarm()
    wall = time.perf_counter() - t_start
    return {
        "frames": frames, "seed": seed, "wall_s": wall,
        "rejected": sum(c["rejected"] for c in per_cat.values()),
        "refused_by_signing": refused_signing,
        "crashes": sum(crashes.values()),
        "crash_kinds": dict(crashes), "crash_examples": crash_frames,
        "per_category": {c: dict(v) for c, v in per_cat.items()},
        **_time_stats(durations),
    }


# ------------------------------------------------------------------------------------------
# (a) the daemon's input path, with its real loop running against the real mock autopilot
# ------------------------------------------------------------------------------------------

_SITE = Path(__file__).resolve().parent.parent / "configs" / "sydney-heads"
_SETPOINT_IDS = (mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
                 mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED)


class _Sink(asyncio.DatagramProtocol):
    """The team radio's place: swallows what the daemon publishes."""

    def __init__(self):
        self.transport = None
        self.received = 0

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        self.received += 1


class _Rig:
    """The daemon under fuzz and what it talks to: the mock autopilot (recording every setpoint's
    arrival on the daemon's clock and any non-finite one), a sink as the team radio, the daemon's
    loop and the mock's physics as tasks, and the log handler that counts contained exceptions."""

    def __init__(self):
        self.setpoint_t: list[float] = []       # daemon clock at each setpoint's arrival at the mock
        self.nonfinite: list[str] = []
        self.transports: list = []
        self.tasks: list = []
        self.exc_counter = _ExcCounter()
        self.dlog = logging.getLogger("mav_bridge.daemon")
        self.saved_log = (self.dlog.level, self.dlog.propagate)


async def _start_rig(team_path, scale: float, quiet: bool) -> _Rig:
    """Step 0: the mock autopilot at the team's first static-barrier point, armed by nobody yet, and
    the team's first boat's daemon (ArduPilot, engage auto, no signing) against it on loopback."""
    from sitl_mock.autopilot import Autopilot, AutopilotConfig, AutopilotEndpoint
    from sitl_mock.clock import SimClock
    from sitl_mock.dynamics import BoatState

    from mav_bridge.config import load_team
    from mav_bridge.daemon.app import Clock, Daemon, decision_config, make_link, settings_from_team

    rig = _Rig()
    rig.team = team = load_team(team_path)
    rig.boat = boat = team.boats[0]
    rig.clock = Clock(scale)
    lon, lat = (float(v) for v in team.site.static_barrier_lonlat(team.n)[0])
    sim = SimClock(scale, max_step_s=0.25)
    rig.ap = ap = Autopilot(AutopilotConfig(sysid=boat.sysid, flavour="ardupilot", gps_lock_s=0.0),
                            BoatState.at(lat, lon, 0.0), sim)
    watcher = mavlink2.MAVLink(None, 250, 1)
    watcher.robust_parsing = True

    class _Recording(AutopilotEndpoint):
        def datagram_received(self, data, addr):
            if len(data) >= 10 and data[0] == _V2 and (data[7] | data[8] << 8 | data[9] << 16) in _SETPOINT_IDS:
                rig.setpoint_t.append(rig.clock.now())
                for m in watcher.parse_buffer(data) or []:
                    if m.get_type().startswith("SET_POSITION_TARGET"):
                        if not all(math.isfinite(v) for v in (m.vx, m.vy, m.vz)):
                            rig.nonfinite.append(str(m))
            super().datagram_received(data, addr)

    loop = asyncio.get_running_loop()
    ep = _Recording(ap)
    ap_transport, _ = await loop.create_datagram_endpoint(lambda: ep, local_addr=("127.0.0.1", 0))
    sink_transport, _ = await loop.create_datagram_endpoint(_Sink, local_addr=("127.0.0.1", 0))
    rig.transports = [ap_transport, sink_transport]
    rig.ap_port = ap_transport.get_extra_info("sockname")[1]
    team_port = sink_transport.get_extra_info("sockname")[1]
    settings = dataclasses.replace(settings_from_team(team, boat), autopilot=f"udpout:127.0.0.1:{rig.ap_port}",
                                   team_link=f"udpout:127.0.0.1:{team_port}", engage_auto=True,
                                   flavour="ardupilot", signing_key=None)
    rig.dcfg = decision_config(team, dataclasses.replace(boat, flavour="ardupilot"))
    rig.daemon = Daemon(settings, rig.dcfg, clock=rig.clock, make_link=make_link)
    rig.dlog.addHandler(rig.exc_counter)
    if rig.dlog.getEffectiveLevel() > logging.ERROR:
        rig.dlog.setLevel(logging.ERROR)        # the counter must see the tracebacks the daemon logs
    if quiet:
        rig.dlog.propagate = False

    async def physics():
        while True:
            dt = sim.tick()
            if dt > 0:
                ep.send_all(ap.update(dt))
            await asyncio.sleep(0.01)

    rig.tasks = [asyncio.ensure_future(physics()), asyncio.ensure_future(rig.daemon.run(install_signals=False))]
    return rig


async def _wait_engaged(rig: _Rig, timeout_s: float) -> None:
    """Step 1: the daemon arms the mock and switches it to GUIDED by itself, and streams."""
    t_wall = time.perf_counter()
    ap = rig.ap
    while not (ap.armed and ap.mode == "GUIDED" and len(rig.setpoint_t) >= 10):
        if time.perf_counter() - t_wall > timeout_s:
            raise RuntimeError(f"the daemon did not engage the mock autopilot within {timeout_s} s "
                               f"(mode {ap.mode}, armed {ap.armed}, {len(rig.setpoint_t)} setpoints)")
        await asyncio.sleep(0.02)


async def _window(rig: _Rig, seconds: float) -> tuple[float, float]:
    """Steps 2 and 4: let ``seconds`` of daemon time pass; (start, end) on the daemon's clock."""
    t_start = rig.clock.now()
    await asyncio.sleep(seconds / rig.clock.scale)
    return t_start, rig.clock.now()


def _frame_source(rig: _Rig, frames: int, seed: int, team_share: float, categories, script):
    """Step 3's input: a function that returns the next (link name, category, datagram), and the
    per-category counters. Generated frames go to the autopilot link (as the autopilot, to our
    system id) or, with probability ``team_share``, the team link (as team-mates or the AIS
    gateway); a script is fed as it is."""
    team, boat = rig.team, rig.boat
    if script is not None:
        scripted = iter(list(script))

        def next_scripted():
            name, data = next(scripted)
            return name, "script", data
        return next_scripted, {"script": Counter()}
    factory_ap = FrameFactory(seed, trusted=((boat.sysid, 1),), targets=(boat.sysid,),
                              exclude=(("HEARTBEAT", (boat.sysid, 1)),), categories=categories)
    mates = [(int(b.sysid), 191) for b in team.boats if b is not boat] + [(250, 1)]
    factory_team = FrameFactory(seed + 1, trusted=tuple(mates), targets=(boat.sysid,), categories=categories)
    gen_ap, gen_team = factory_ap.frames(frames), factory_team.frames(frames)
    pick = random.Random(seed + 2)

    def next_generated():
        name = "team" if pick.random() < team_share else "autopilot"
        cat, data = next(gen_team if name == "team" else gen_ap)
        return name, cat, data
    return next_generated, {c: Counter() for c in CATEGORIES}


async def _feed(rig: _Rig, next_frame, per_cat: dict, frames: int, rate_hz: float, dog: _Watchdog) -> dict:
    """Step 3: ``frames`` datagrams, paced at ``rate_hz`` wall frames per second in batches every 5 ms,
    straight into the ``datagram_received`` of the protocol objects the daemon's own UDP transports
    deliver to (the exact input path). Counts per category what decoded, and times each frame;
    an exception escaping the input path is a crash."""
    links = {"autopilot": rig.daemon.ap, "team": rig.daemon.team}
    protocols = {n: link.transport.get_protocol() for n, link in links.items()}
    peer = ("127.0.0.1", rig.ap_port)
    errs0 = {n: link.parse_errors for n, link in links.items()}
    fed = {"autopilot": 0, "team": 0}
    escaped: Counter = Counter()
    durations: list[float] = []
    batch_s = 0.005
    t_fuzz_wall = time.perf_counter()
    sent = 0
    dog.arm()
    while sent < frames:
        due = min(frames, int((time.perf_counter() - t_fuzz_wall) * rate_hz) + 1)
        while sent < due:
            name, cat, data = next_frame()
            link = links[name]
            n0 = link.messages_in
            t_a = time.perf_counter()
            try:
                protocols[name].datagram_received(data, peer)
            except Exception as exc:        # noqa: BLE001 - the input path must never raise
                escaped[_crash_key(exc, f"{name} link datagram_received")] += 1
            durations.append(time.perf_counter() - t_a)
            got = link.messages_in - n0
            per_cat[cat]["frames"] += 1
            per_cat[cat]["decoded_messages"] += got
            if not got:
                per_cat[cat]["rejected"] += 1
            fed[name] += 1
            sent += 1
        dog.arm()
        await asyncio.sleep(batch_s)
    dog.disarm()
    return {"fed": fed, "escaped": escaped, "durations": durations, "fuzz_wall_s": time.perf_counter() - t_fuzz_wall,
            "parse_errors": {n: link.parse_errors - errs0[n] for n, link in links.items()}}


def _fuzz_report(rig: _Rig, fed: dict, per_cat: dict, times: tuple, statustexts_before: int, *, frames: int,
                 seed: int, rate_hz: float) -> dict:
    """Step 5: what the fuzz did to the daemon and the stream (see :func:`fuzz_daemon`)."""
    t0, t1, t2, t3 = times
    ap, daemon, nominal_s = rig.ap, rig.daemon, rig.dcfg.timing.period_s
    engaged_after = daemon.engagement.state == "engaged" and ap.mode == "GUIDED" and ap.armed
    failsafe_texts = [t for t in ap.statustexts[statustexts_before:] if "not received" in t]
    return {
        "frames": frames, "seed": seed, "clock_scale": rig.clock.scale, "rate_hz": rate_hz,
        "fuzz_wall_s": fed["fuzz_wall_s"], "fuzz_sim_s": t2 - t1,
        "fed": fed["fed"],
        "rejected": sum(c["rejected"] for c in per_cat.values()),
        "parse_errors": fed["parse_errors"],
        "crashes": sum(fed["escaped"].values()), "crash_kinds": dict(fed["escaped"]),
        "contained_exceptions": rig.exc_counter.count, "contained_kinds": dict(rig.exc_counter.samples),
        "per_category": {c: dict(v) for c, v in per_cat.items()},
        **_time_stats(fed["durations"]),
        "setpoint_period": {
            "baseline": period_stats([t for t in rig.setpoint_t if t0 <= t < t1], nominal_s),
            "during_fuzz": period_stats([t for t in rig.setpoint_t if t1 <= t < t2], nominal_s),
            "after": period_stats([t for t in rig.setpoint_t if t2 <= t < t3], nominal_s),
        },
        "nonfinite_setpoints": len(rig.nonfinite), "nonfinite_examples": rig.nonfinite[:3],
        "autopilot_guided_timeouts": len(failsafe_texts),
        "engaged_after": engaged_after,
        "daemon_stats": daemon.stats.summary(),
        "autopilot_counters": dict(ap.counters),
    }


async def _close_rig(rig: _Rig) -> None:
    """Step 6: stop the daemon (bounded), cancel the tasks, restore the daemon's logger, close the sockets."""
    rig.daemon.stop()
    with contextlib.suppress(Exception):
        await asyncio.wait_for(asyncio.shield(rig.tasks[1]), 10)
    for t in rig.tasks:
        t.cancel()
    for t in rig.tasks:
        with contextlib.suppress(BaseException):
            await t
    rig.dlog.removeHandler(rig.exc_counter)
    rig.dlog.setLevel(rig.saved_log[0])
    rig.dlog.propagate = rig.saved_log[1]
    for tr in rig.transports:
        tr.close()


async def _daemon_fuzz(frames: int, seed: int, *, team_path, clock_scale: float, rate_hz: float,
                       baseline_s: float, after_s: float, team_share: float, hang_s: float,
                       engage_timeout_s: float, quiet: bool, categories, script) -> dict:
    """:func:`fuzz_daemon` as its steps: start, engage, baseline, fuzz, after, report, close."""
    if script is not None:
        script = list(script)
        frames = len(script)
    rig = await _start_rig(team_path, float(clock_scale), quiet)
    dog = _Watchdog(hang_s)
    try:
        await _wait_engaged(rig, engage_timeout_s)
        t0, t1 = await _window(rig, baseline_s)
        statustexts_before = len(rig.ap.statustexts)
        next_frame, per_cat = _frame_source(rig, frames, seed, team_share, categories, script)
        fed = await _feed(rig, next_frame, per_cat, frames, rate_hz, dog)
        t2, t3 = await _window(rig, after_s)
        return _fuzz_report(rig, fed, per_cat, (t0, t1, t2, t3), statustexts_before, frames=frames, seed=seed,
                            rate_hz=rate_hz)
    finally:
        dog.disarm()
        await _close_rig(rig)


def fuzz_daemon(frames: int, seed: int, *, team_path=None, clock_scale: float = 5.0, rate_hz: float = 2000.0,
                baseline_s: float = 3.0, after_s: float = 6.0, team_share: float = 0.5, hang_s: float = 30.0,
                engage_timeout_s: float = 30.0, quiet: bool = False, categories=CATEGORIES,
                script=None) -> dict:
    """Fuzz the daemon's two MAVLink input parsers while its real loop streams setpoints to the mock.

    Parameters
    ----------
    frames : int
        Datagrams pushed (each into the autopilot link's or the team link's
        datagram protocol, chosen at random with ``team_share``).
    seed : int
    team_path : path, optional
        Team file (default: ``configs/sydney-heads``); the daemon is its first boat.
    clock_scale : float
        Daemon and mock run this many times faster than real time.
    rate_hz : float
        Fuzz frames per wall second (paced in 5 ms batches on the daemon's loop).
    baseline_s, after_s : float
        Daemon-clock seconds of setpoint stream measured before and after the fuzz.
    categories : sequence of str
        Frame categories to draw from (default: all).
    script : sequence of (link, bytes), optional
        Feed exactly these datagrams (``link`` is ``"autopilot"`` or ``"team"``) instead of
        generated ones, at ``rate_hz`` (``frames`` is then ignored): a reproducer.

    Returns
    -------
    dict
        Counts per category (frames, decoded messages, rejected), parse errors
        per link, crashes (exceptions escaping the input path), contained exceptions
        (caught and logged by the daemon), time per frame, setpoint period
        statistics (daemon-clock seconds, at the autopilot) before, during and
        after the fuzz, non-finite setpoints, guided timeouts of the autopilot.
    """
    return asyncio.run(_daemon_fuzz(frames, seed, team_path=team_path or _SITE, clock_scale=clock_scale,
                                    rate_hz=rate_hz, baseline_s=baseline_s, after_s=after_s,
                                    team_share=team_share, hang_s=hang_s, engage_timeout_s=engage_timeout_s,
                                    quiet=quiet, categories=categories, script=script))


def run_fuzz(frames: int, seed: int, **kw) -> dict:
    """The whole fuzz: ``frames`` datagrams into the daemon's input path and ``frames`` into the mock's.

    Keyword arguments go to :func:`fuzz_daemon`. Returns ``{"frames", "seed",
    "daemon": {...}, "mock": {...}, "crashes", "rejected", "max_frame_s",
    "setpoint_period_during_fuzz", "wall_s"}``; ``crashes`` (exceptions that escaped
    either input path) must be 0.
    """
    t0 = time.perf_counter()
    d = fuzz_daemon(frames, seed, **kw)
    m = fuzz_mock(frames, seed)
    return {
        "frames": frames, "seed": seed,
        "crashes": d["crashes"] + m["crashes"],
        "contained_exceptions": d["contained_exceptions"],
        "rejected": {"daemon": d["rejected"], "mock": m["rejected"]},
        "max_frame_s": max(d["max_frame_s"], m["max_frame_s"]),
        "setpoint_period_during_fuzz": d["setpoint_period"]["during_fuzz"],
        "daemon": d, "mock": m,
        "wall_s": time.perf_counter() - t0,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m lab.fuzz",
                                description="Fuzz the daemon's and the mock autopilot's MAVLink input paths.")
    p.add_argument("--frames", type=int, default=100_000, help="datagrams into each path (default 100000)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--clock-scale", type=float, default=5.0)
    p.add_argument("--rate", type=float, default=2000.0, help="fuzz frames per wall second into the daemon")
    p.add_argument("--out", metavar="FILE.json", help="also write the result here")
    a = p.parse_args(argv)
    r = run_fuzz(a.frames, a.seed, clock_scale=a.clock_scale, rate_hz=a.rate, quiet=True)
    text = json.dumps(r, indent=1, default=str)
    if a.out:
        Path(a.out).write_text(text + "\n", encoding="utf-8")
    print(text)
    return 0 if r["crashes"] == 0 else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
