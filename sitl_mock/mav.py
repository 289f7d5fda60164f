"""MAVLink 2 codec helpers for the mock: the pymavlink generated codec, no ``mavutil``.

``Codec`` wraps one ``pymavlink.dialects.v20.common.MAVLink`` object per
(system, component) we speak as: ``encode(msg) -> bytes`` (sequence numbers
and optional signing handled by pymavlink), ``decode(data) -> list`` of
messages. Bad data (CRC, or a signature that fails) comes back as
``BAD_DATA`` messages; ``Codec.rejected_unsigned`` / ``rejected_bad_signature``
count messages refused by signing.
"""

from __future__ import annotations

import hashlib
import time

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["mavlink2", "Codec", "signing_key", "SIGNING_EPOCH_S"]

#: MAVLink signing timestamps count 10 us units since 2015-01-01 UTC
SIGNING_EPOCH_S = 1420070400

_IFLAG_SIGNED = 0x01


def signing_key(text_or_bytes) -> bytes:
    """A 32-byte signing key from 64 hex characters, 32 raw bytes, or a passphrase (sha256).

    Examples
    --------
    >>> len(signing_key("correct horse"))
    32
    >>> signing_key("00" * 32) == bytes(32)
    True
    """
    if isinstance(text_or_bytes, (bytes, bytearray)):
        if len(text_or_bytes) != 32:
            raise ValueError(f"a raw signing key must be 32 bytes (got {len(text_or_bytes)})")
        return bytes(text_or_bytes)
    text = str(text_or_bytes).strip()
    if not text:
        raise ValueError("empty signing key")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode()).digest()


class _Sink:
    __slots__ = ("chunks",)

    def __init__(self):
        self.chunks: list[bytes] = []

    def write(self, data):
        self.chunks.append(bytes(data))


class Codec:
    """Encode and decode MAVLink 2 as one (sysid, compid).

    Parameters
    ----------
    sysid, compid : int
        Our identity on the link.
    key : bytes or None
        32-byte signing key. With a key, outgoing messages are signed and
        incoming ones must be signed with it, except the message ids in
        ``allow_unsigned`` (read-only traffic such as a GCS heartbeat).
    link_id : int
        Signing link id.
    """

    def __init__(self, sysid: int, compid: int, *, key: bytes | None = None, link_id: int = 0,
                 allow_unsigned: frozenset[int] = frozenset()):
        self._sink = _Sink()
        self.mav = mavlink2.MAVLink(self._sink, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.rejected_unsigned = 0
        self.rejected_bad_signature = 0
        self.key = key
        if key is not None:
            s = self.mav.signing
            s.secret_key = key
            s.sign_outgoing = True
            s.link_id = link_id
            # the transport layer may read the wall clock: signing timestamps are wall-based by spec
            s.timestamp = int((time.time() - SIGNING_EPOCH_S) * 100_000)
            allowed = frozenset(allow_unsigned)
            s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allowed

    @property
    def sysid(self) -> int:
        return self.mav.srcSystem

    def encode(self, msg) -> bytes:
        """Pack ``msg`` (a pymavlink message object) into one datagram."""
        self.mav.send(msg)
        out = b"".join(self._sink.chunks)
        self._sink.chunks.clear()
        return out

    def reset_parser(self) -> None:
        """Forget any partial packet: each UDP datagram is parsed on its own, so a forged or
        truncated header in one datagram cannot swallow the packets of the next."""
        m = self.mav
        m.buf = bytearray()
        m.buf_index = 0
        m.expected_length = mavlink2.HEADER_LEN_V1 + 2
        m.have_prefix_error = False

    def decode(self, data: bytes) -> list:
        """All messages in one datagram ``data``; signing refusals are counted and dropped."""
        self.reset_parser()
        try:
            msgs = self.mav.parse_buffer(data) or []
        except mavlink2.MAVError:
            return []
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                if self.key is not None and "signature" in str(getattr(m, "reason", "")).lower():
                    if self._is_signed(m):
                        self.rejected_bad_signature += 1
                    else:
                        self.rejected_unsigned += 1
                continue
            out.append(m)
        return out

    @staticmethod
    def _is_signed(bad) -> bool:
        raw = bytes(getattr(bad, "data", b"") or b"")
        return len(raw) > 2 and raw[0] == mavlink2.PROTOCOL_MARKER_V2 and bool(raw[2] & _IFLAG_SIGNED)
