"""The boat-side mission-protocol client (mav_bridge.mission) against the sans-IO mock autopilot,
through a lossy in-process link: a lost MISSION_COUNT answer or item request is recovered, a
partial upload fails cleanly on our side (MissionError naming the step) and on the autopilot's
(it abandons the transfer and keeps its old fence); parameters come back as set."""

from __future__ import annotations

import asyncio

import pytest

from mav_bridge.daemon.links import mavlink2
from mav_bridge.fence import CMD_INCLUSION
from mav_bridge.mission import MISSION_TYPES, MissionClient, MissionError, MissionItem
from sitl_mock.autopilot import Autopilot, AutopilotConfig
from sitl_mock.clock import ManualClock
from sitl_mock.dynamics import BoatState

FENCE = MISSION_TYPES["fence"]
SQUARE = [(-33.829, 151.299), (-33.829, 151.301), (-33.831, 151.301), (-33.831, 151.299)]
ITEMS = [MissionItem(command=CMD_INCLUSION, frame=0, param1=4.0, x=int(round(la * 1e7)), y=int(round(lo * 1e7)),
                     autocontinue=0) for la, lo in SQUARE]


class LossyLink:
    """Our side of a link to a sans-IO autopilot: ``drop(direction, msg)`` decides what is lost; the
    autopilot's clock runs at real time on the test's event loop."""

    def __init__(self, flavour: str, drop=lambda direction, msg: False):
        self.clock = ManualClock()
        self.ap = Autopilot(AutopilotConfig(sysid=1, flavour=flavour, gps_lock_s=0.0),
                            BoatState.at(-33.83, 151.30), self.clock)
        self.ap.open_link("gcs")
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=190)
        self.mav.robust_parsing = True
        self._in = mavlink2.MAVLink(None, srcSystem=1, srcComponent=190)
        self._in.robust_parsing = True
        self.drop = drop
        self.client: MissionClient | None = None
        self.sent: list[str] = []

    def send(self, msg) -> bool:
        self.sent.append(msg.get_type())
        if self.drop("up", msg):
            return True
        self._deliver(self.ap.handle(msg.pack(self.mav), "gcs"))
        return True

    def _deliver(self, out):
        for key, data in out:
            if key != "gcs":
                continue
            for m in self._in.parse_buffer(data) or []:
                if not self.drop("down", m) and self.client is not None:
                    self.client.handle(m)

    async def tick(self, dt_s: float = 0.01):
        while True:
            await asyncio.sleep(dt_s)
            self.clock.advance(dt_s)
            self._deliver(self.ap.step(dt_s))


async def _with(link: LossyLink, coro_fn, timeout_s: float = 1.5, retries: int = 5):
    link.client = MissionClient(link, 1, 1, timeout_s=timeout_s, retries=retries)
    ticker = asyncio.ensure_future(link.tick())
    try:
        return await asyncio.wait_for(coro_fn(link.client), 60)
    finally:
        ticker.cancel()


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_upload_download_and_parameters(flavour):
    link = LossyLink(flavour)

    async def body(c):
        await c.upload(ITEMS, FENCE)
        got = await c.download(FENCE)
        name, int32 = ("GF_ACTION", True) if flavour == "px4" else ("FENCE_ACTION", False)
        echo = await c.set_param(name, 3, int32=int32, bytewise=flavour == "px4")
        return got, echo, await c.get_param(name, int32=int32, bytewise=flavour == "px4")

    got, echo, read = asyncio.run(_with(link, body))
    assert [(i.command, i.param1, i.x, i.y) for i in got] == [(i.command, i.param1, i.x, i.y) for i in ITEMS]
    assert echo == read == 3
    assert len(link.ap.fence.inclusions) == 1


def test_a_lost_answer_to_mission_count_is_recovered_by_sending_it_again():
    lost = {"n": 0}

    def drop(direction, m):
        if direction == "down" and m.get_type() == "MISSION_REQUEST_INT" and lost["n"] == 0:
            lost["n"] += 1
            return True
        return False

    link = LossyLink("ardupilot", drop)
    asyncio.run(_with(link, lambda c: c.upload(ITEMS, FENCE), timeout_s=0.3))
    assert lost["n"] == 1 and link.sent.count("MISSION_COUNT") >= 2 and link.client.resent >= 1
    assert len(link.ap.mission.items(FENCE)) == 4


def test_a_lost_item_is_asked_for_again_by_the_autopilot_and_answered():
    lost = {"n": 0}

    def drop(direction, m):
        if direction == "up" and m.get_type() == "MISSION_ITEM_INT" and m.seq == 2 and lost["n"] == 0:
            lost["n"] += 1
            return True
        return False

    link = LossyLink("ardupilot", drop)
    asyncio.run(_with(link, lambda c: c.upload(ITEMS, FENCE)))
    assert lost["n"] == 1 and link.sent.count("MISSION_ITEM_INT") == 5       # item 2 twice
    assert link.ap.mission.counters["requests_resent"] >= 1
    assert len(link.ap.mission.items(FENCE)) == 4


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_a_partial_upload_fails_cleanly_on_both_sides(flavour):
    cut = {"after": None}

    def drop(direction, m):                     # the radio dies after item 1
        if direction == "up" and m.get_type() == "MISSION_ITEM_INT" and m.seq == 1:
            cut["after"] = True
        return bool(cut["after"])

    link = LossyLink(flavour, drop)
    link.ap.mission._stores[FENCE] = []
    with pytest.raises(MissionError, match="no request for the next item after 3 waits"):
        asyncio.run(_with(link, lambda c: c.upload(ITEMS, FENCE), timeout_s=0.2, retries=2))
    # the autopilot gives the transfer up by itself and keeps no half fence
    for _ in range(1000):
        link.clock.advance(0.01)
        link.ap.step(0.01)
    assert not link.ap.mission.busy and link.ap.mission.items(FENCE) == []


def test_no_answer_at_all_names_the_step():
    link = LossyLink("ardupilot", lambda d, m: True)
    with pytest.raises(MissionError, match="no answer to MISSION_COUNT after 3 waits"):
        asyncio.run(_with(link, lambda c: c.upload(ITEMS, FENCE), timeout_s=0.1, retries=2))
    with pytest.raises(MissionError, match="waiting for the count of fence items: no answer after 3 requests"):
        asyncio.run(_with(link, lambda c: c.download(FENCE), timeout_s=0.1, retries=2))
