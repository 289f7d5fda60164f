"""Telemetry logs (.tlog): every datagram sent or received, prefixed by its time.

Format (what MAVProxy writes and pymavlink's ``mavlogdump.py`` reads): for
each packet, an 8-byte big-endian unsigned microsecond UNIX timestamp, then
the raw MAVLink bytes. The mock stamps packets with ``epoch_s`` (the wall
time when the world started, read once outside the physics) plus the
simulated time, so a log replays on the simulated time line.
"""

from __future__ import annotations

import struct
from pathlib import Path

__all__ = ["TlogWriter"]

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append packets to a .tlog file.

    Parameters
    ----------
    path : str or Path
    epoch_s : float
        UNIX time of simulated time 0.
    """

    def __init__(self, path, epoch_s: float):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._epoch_us = int(epoch_s * 1e6)
        self.packets = 0

    def write(self, sim_t_s: float, data: bytes) -> None:
        if self._f.closed:
            return
        self._f.write(_STAMP.pack(self._epoch_us + int(sim_t_s * 1e6)))
        self._f.write(data)
        self.packets += 1

    def flush(self) -> None:
        if not self._f.closed:
            self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()
