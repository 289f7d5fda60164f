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
import hmac
import time

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["mavlink2", "Codec", "signing_key", "SIGNING_EPOCH_S"]

#: MAVLink signing timestamps count 10 us units since 2015-01-01 UTC
SIGNING_EPOCH_S = 1420070400
#: a stream not seen before may start at most this far (10 us units: one minute) behind our timestamp
_NEW_STREAM_WINDOW = 60 * 100_000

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
            # pymavlink's own check records the stream's timestamp BEFORE it checks the HMAC, so
            # one forged packet with a far-future timestamp locks the genuine stream out
            self.mav.check_signature = self._check_signature

    def _check_signature(self, msgbuf, src_system: int, src_component: int) -> bool:
        """MAVLink 2 signature check in the spec's order: the HMAC first, then the timestamp.

        Signature = first 6 bytes of SHA-256(key + packet up to and including the
        timestamp). A stream is (link id, system, component); its timestamps must
        increase; a new stream may start at most one minute behind our timestamp.
        Only a correctly signed packet moves a stream's (or our) timestamp.
        """
        s = self.mav.signing
        buf = bytes(msgbuf)
        if s.secret_key is None or len(buf) < 10 + 2 + 13:
            return False
        digest = hashlib.sha256(s.secret_key + buf[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, buf[-6:]):
            return False
        stream = (buf[-13], src_system, src_component)
        ts = int.from_bytes(buf[-12:-6], "little")
        last = s.stream_timestamps.get(stream)
        if last is not None:
            if ts <= last:
                return False                  # replayed or reordered
        elif ts + _NEW_STREAM_WINDOW < s.timestamp:
            return False                      # a new stream starting more than a minute ago
        s.stream_timestamps[stream] = ts
        s.timestamp = max(s.timestamp, ts)
        return True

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

    def decode(self, data: bytes, *, stream: bool = False) -> list:
        """All messages in one datagram ``data``; signing refusals are counted and dropped.

        ``stream=True`` (a TCP link): ``data`` continues the bytes read before, so a packet split
        across two reads is kept and completed, not thrown away."""
        if not stream:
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
