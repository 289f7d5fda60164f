"""Hostile MAVLink input (issue 9): the quick fuzz (10,000 frames into each input path) and the bugs it found.

The fuzz itself is ``lab.fuzz`` (``run_fuzz`` is the full 100,000-frame version the fault
campaign calls). Here:

- the frame factory is checked first, so a fuzz that silently stopped reaching the handlers
  (every frame rejected at the CRC) would fail a test instead of passing vacuously;
- 10,000 frames into the mock autopilot's input path (sans-IO ``Autopilot.receive`` plus
  ``update``, ArduPilot and PX4, one signed): no exception escapes, no frame hangs;
- 10,000 frames into the daemon's two input paths while its real loop streams setpoints to
  the real mock autopilot over loopback UDP (clocks sped up 2x): no exception escapes, no
  frame hangs, no non-finite setpoint reaches the autopilot, counts of rejected frames per
  category; and the stream keeps its period;
- one minimal reproducer per bug found: regression tests for those already fixed, strict xfail
  for those still open (each turns into a failure, "XPASS strict", once fixed, so the marker
  goes with the fix). Descriptions in the issue 9 report.

Time bounds below are hang detectors (a frame that takes seconds is stuck), not benchmarks.
"""

import asyncio
import math
import socket

import pytest

from lab.fuzz import CATEGORIES, FrameFactory, fuzz_daemon, fuzz_mock, period_stats
from pymavlink.dialects.v20 import common as mavlink2

QUICK_FRAMES = 10_000
SEED = 1
#: a frame that takes this long is stuck (the fastest path takes tens of microseconds)
HANG_S = 2.0


def _decode_fresh(data: bytes):
    """Messages a fresh pymavlink parser gets from one datagram (no state carried over)."""
    mav = mavlink2.MAVLink(None, 255, 0)
    mav.robust_parsing = True
    return [m for m in (mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]


# -------------------------------------------------------------------------------------------
# the factory
# -------------------------------------------------------------------------------------------

def test_factory_is_seeded_and_makes_every_category():
    t = 1.7e9
    a = list(FrameFactory(7, now_unix_s=t).frames(300))
    b = list(FrameFactory(7, now_unix_s=t).frames(300))
    c = list(FrameFactory(8, now_unix_s=t).frames(300))
    assert [d for _, d in a] == [d for _, d in b]
    assert [d for _, d in a] != [d for _, d in c]
    assert {cat for cat, _ in a} == set(CATEGORIES)
    assert all(isinstance(d, bytes) and len(d) >= 1 for _, d in a)
    with pytest.raises(ValueError, match="unknown fuzz category"):
        FrameFactory(1).frame("nice_frames")


@pytest.mark.parametrize("cat", ["garbage_payload", "field_extremes", "wrong_sysid", "v1"])
def test_valid_categories_pass_the_crc_and_reach_the_handlers(cat):
    """These frames are CRC-correct: a fresh parser decodes nearly all of them (else the fuzz
    would only ever exercise the CRC check)."""
    f = FrameFactory(3)
    decoded = sum(bool(_decode_fresh(f.frame(cat))) for _ in range(300))
    assert decoded >= 0.9 * 300, decoded


@pytest.mark.parametrize("cat", ["bad_crc", "truncated", "huge_length", "bad_incompat"])
def test_broken_categories_never_decode_on_their_own(cat):
    f = FrameFactory(4)
    decoded = sum(bool(_decode_fresh(f.frame(cat))) for _ in range(300))
    assert decoded <= 0.02 * 300, decoded


def test_extremes_hit_the_dangerous_values_in_handled_messages():
    """field_extremes puts NaN/inf into the floats of the messages the handlers act on."""
    f = FrameFactory(5)
    seen = set()
    for _ in range(3000):
        for m in _decode_fresh(f.frame("field_extremes")):
            if m.get_type() in ("SET_POSITION_TARGET_GLOBAL_INT", "COMMAND_LONG"):
                for v in m.to_dict().values():
                    if isinstance(v, float) and not math.isfinite(v):
                        seen.add((m.get_type(), "nan" if math.isnan(v) else "inf"))
    assert {("SET_POSITION_TARGET_GLOBAL_INT", "nan"), ("COMMAND_LONG", "inf")} <= seen


def test_period_stats_counts_missing_setpoints():
    t = [0.0, 0.1, 0.2, 0.5, 0.6]          # 0.2 -> 0.5: two setpoints missing
    s = period_stats(t, 0.1)
    assert s["gaps"] == 1 and s["missed"] == 2 and s["max_s"] == pytest.approx(0.3)
    assert s["median_s"] == pytest.approx(0.1)


# -------------------------------------------------------------------------------------------
# (b) the mock autopilot's input path
# -------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def mock_result():
    return fuzz_mock(QUICK_FRAMES, SEED, hang_s=60.0)


def test_mock_input_path_survives_the_quick_fuzz(mock_result):
    r = mock_result
    print({k: r[k] for k in ("frames", "rejected", "refused_by_signing", "crashes", "max_frame_s", "wall_s")})
    assert r["frames"] == QUICK_FRAMES
    assert r["crashes"] == 0, r["crash_kinds"]
    assert r["max_frame_s"] < HANG_S
    per = r["per_category"]
    assert set(per) == set(CATEGORIES) and all(per[c]["frames"] > 0 for c in CATEGORIES)
    # garbage is refused, valid frames get through, the signed autopilot refuses forgeries
    assert 0 < r["rejected"] < QUICK_FRAMES
    assert per["field_extremes"]["decoded_messages"] > 0
    assert per["bad_crc"]["rejected"] > 0.8 * per["bad_crc"]["frames"]
    assert r["refused_by_signing"] > 0


# -------------------------------------------------------------------------------------------
# (a) the daemon's input paths, with its loop streaming to the real mock autopilot
# -------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def daemon_result():
    return fuzz_daemon(QUICK_FRAMES, SEED, clock_scale=2.0, rate_hz=2000.0, hang_s=60.0)


def test_daemon_input_path_survives_the_quick_fuzz(daemon_result):
    """No exception escapes either link's datagram path, no frame hangs, nothing non-finite is
    ever sent to the autopilot, every category is fed, garbage is counted as rejected."""
    r = daemon_result
    print({k: r[k] for k in ("fed", "rejected", "parse_errors", "crashes", "contained_exceptions",
                             "max_frame_s", "fuzz_sim_s", "autopilot_guided_timeouts")})
    print(r["setpoint_period"])
    assert sum(r["fed"].values()) == QUICK_FRAMES and min(r["fed"].values()) > 0.3 * QUICK_FRAMES
    assert r["crashes"] == 0, r["crash_kinds"]
    assert r["max_frame_s"] < HANG_S
    assert r["nonfinite_setpoints"] == 0, r["nonfinite_examples"]
    per = r["per_category"]
    assert all(per[c]["frames"] > 0 for c in CATEGORIES)
    assert r["parse_errors"]["autopilot"] > 0 and r["parse_errors"]["team"] > 0
    assert per["bad_crc"]["rejected"] > 0.8 * per["bad_crc"]["frames"]
    assert r["setpoint_period"]["baseline"]["setpoints"] > 0      # it was streaming before the fuzz


def test_daemon_keeps_its_setpoint_period_during_the_quick_fuzz(daemon_result):
    """DESIGN sec. 4 / STYLE (MAVProxy): a fault in one input does not stop the setpoint stream.
    During the fuzz the autopilot keeps getting setpoints at the configured period (before the
    daemon checked position ranges on arrival it got 3 in 12.8 s, 2 in 100 s in the full run): the median
    interval is the period, at least 60 % of the periods have their setpoint (the rest is what a busy
    machine costs the loop), the autopilot's
    guided timeout never fires, and the daemon caught no exception on its way."""
    r = daemon_result
    sp = r["setpoint_period"]["during_fuzz"]
    expected = r["fuzz_sim_s"] / sp.get("nominal_s", 0.1)
    assert r["contained_exceptions"] == 0, r["contained_kinds"]
    assert sp["setpoints"] >= 0.6 * expected, sp          # loose: a busy 2-core machine loses ticks too
    assert 0.8 <= sp["median_s"] / sp["nominal_s"] <= 1.25, sp
    assert r["autopilot_guided_timeouts"] == 0


# -------------------------------------------------------------------------------------------
# minimal reproducers of what the fuzz found
# -------------------------------------------------------------------------------------------

def _mock_autopilot(flavour="ardupilot"):
    from sitl_mock.autopilot import Autopilot, AutopilotConfig
    from sitl_mock.clock import ManualClock
    from sitl_mock.dynamics import BoatState
    from sitl_mock.mav import Codec

    clock = ManualClock()
    ap = Autopilot(AutopilotConfig(sysid=1, flavour=flavour, gps_lock_s=0.0), BoatState.at(-33.83, 151.30, 0.0),
                   clock)
    gcs = Codec(255, 190)
    ap.receive(gcs.encode(mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)))
    ap.receive(gcs.encode(mavlink2.MAVLink_command_long_message(1, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0)))
    assert ap.armed and ap.mode == "GUIDED"
    return ap, clock, gcs


def test_mock_survives_a_nan_velocity_setpoint():
    """A setpoint with vx = NaN (a valid MAVLink float) must not poison the boat: ArduPilot
    rejects non-finite targets. Found by this fuzz (fuzz_mock seed 3): update() raised in
    _send_global_position (int(NaN)), which in World.step ended the whole mock world; fixed in
    e6d128b (non-finite setpoints dropped)."""
    ap, clock, gcs = _mock_autopilot()
    ap.receive(gcs.encode(mavlink2.MAVLink_set_position_target_global_int_message(
        0, 1, 1, 5, 0x0DC7, 0, 0, 0, math.nan, 0.0, 0.0, 0, 0, 0, 0, 0)))
    clock.advance(0.05)
    ap.update(0.05)
    assert math.isfinite(ap.state.north_m) and math.isfinite(ap.state.heading_rad)


@pytest.mark.parametrize("command,params", [(176, (math.inf, 15.0)), (176, (1.0, math.inf)),
                                            (512, (math.inf, 0.0)), (511, (math.inf, 1e5))])
def test_mock_answers_a_command_with_an_infinite_parameter(command, params):
    """int(float('inf')) raises: the mock must answer (a COMMAND_ACK), not crash. Found by this fuzz
    (fuzz_mock 30,000 frames, seed 1: OverflowError in _cmd_set_mode); fixed in e6d128b."""
    ap, clock, gcs = _mock_autopilot()
    out = ap.receive(gcs.encode(mavlink2.MAVLink_command_long_message(1, 1, command, 0, *params, 0, 0, 0, 0, 0)))
    acks = [m for d in out for m in _decode_fresh(d) if m.get_type() == "COMMAND_ACK"]
    assert acks and acks[0].command == command


def test_one_short_datagram_does_not_swallow_the_next_datagrams():
    """On UDP every datagram holds whole MAVLink packets. A 3-byte datagram whose header claims a
    255-byte payload must cost nothing but itself. A stream parser carried across datagrams waits
    for 267 bytes and loses the next ten 24-byte position reports (measured before links.py parsed
    each datagram from a clean state, commit a2f8d52): one small datagram per second from anyone
    who can reach the port would blank the daemon's own position, signed link or not."""
    from mav_bridge.daemon.links import MavLink, parse_connection

    async def body():
        got = []
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        link = MavLink(parse_connection(f"udpin:127.0.0.1:{port}"), 1, 191, name="autopilot",
                       on_message=lambda m, _l: got.append(m))
        await link.open()
        src = mavlink2.MAVLink(None, 1, 1)
        good = [src.global_position_int_encode(i, -338300000, 1513000000, 0, 0, 0, 0, 0, 0).pack(src)
                for i in range(20)]
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
                tx.sendto(b"\xfd\xff\x00", ("127.0.0.1", port))
                for g in good:
                    tx.sendto(g, ("127.0.0.1", port))
                for _ in range(200):
                    if len(got) >= 20:
                        break
                    await asyncio.sleep(0.01)
                await asyncio.sleep(0.1)
        finally:
            link.close()
        return got

    got = asyncio.run(asyncio.wait_for(body(), 30))
    assert len(got) == 20, f"{len(got)} of 20 valid datagrams decoded after one 3-byte datagram"


def test_an_out_of_range_ais_latitude_does_not_stop_the_setpoint_stream():
    """AIS_VESSEL.lat is an int32 in degE7, so 91 deg (AIS 'not available') or 214 deg is a valid
    packet. Found by this fuzz: the daemon stored it and every control tick failed ("decision step
    failed: not commanding", pyproj: invalid latitude) for track_timeout_s (5 s), longer than
    ArduPilot's guided timeout (3 s): the boat stopped (10k quick fuzz: 139 such ticks, 3 setpoints
    in 12.8 s). Measured through the real loop: 20 such packets over the fuzz window."""
    src = mavlink2.MAVLink(None, 250, 1)
    bad = src.ais_vessel_encode(503000099, 910000000, 1513000000, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, b"", b"",
                                0, 0x7F).pack(src)
    r = fuzz_daemon(20, SEED, clock_scale=2.0, rate_hz=4.0, team_share=1.0, baseline_s=2.0, after_s=2.0,
                    script=[("team", bad)] * 20)
    sp = r["setpoint_period"]["during_fuzz"]
    assert r["contained_exceptions"] == 0, r["contained_kinds"]
    assert sp["setpoints"] >= 0.8 * r["fuzz_sim_s"] / 0.1, sp
    assert r["autopilot_guided_timeouts"] == 0
