"""The engagement state machine (mav_bridge/daemon/engage.py): pure, clock given."""

from mav_bridge.daemon.engage import PX4_HOLD, Engagement, Heartbeat, is_guided, mode_name

GUIDED, HOLD = 15, 4
OFFBOARD = 6 << 16


def _kinds(actions):
    return [a.kind for a in actions]


def test_auto_ardupilot_switches_then_arms_and_retries_until_engaged():
    e = Engagement("ardupilot", auto=True, retry_s=1.0)
    acts, ev = e.step(0.0, Heartbeat(False, HOLD, 0.0), was_streaming=False)
    assert _kinds(acts) == ["guided", "arm"] and e.state == "engaging" and not e.streaming
    assert e.step(0.5, Heartbeat(False, HOLD, 0.5), was_streaming=False)[0] == []      # not before retry_s
    assert _kinds(e.step(1.0, Heartbeat(False, GUIDED, 1.0), was_streaming=False)[0]) == ["arm"]
    acts, ev = e.step(1.2, Heartbeat(True, GUIDED, 1.2), was_streaming=False)
    assert acts == [] and e.state == "engaged" and e.streaming and e.engaged_by_self
    assert [x.kind for x in ev] == ["engaged"]


def test_manual_never_acts_and_engages_when_the_operator_does():
    e = Engagement("ardupilot", auto=False)
    for t in range(10):
        acts, _ = e.step(float(t), Heartbeat(t > 5, HOLD, float(t)), was_streaming=False)
        assert acts == []
    assert e.state == "standby"
    e.step(10.0, Heartbeat(True, GUIDED, 10.0), was_streaming=False)
    assert e.state == "engaged" and not e.engaged_by_self


def test_operator_override_is_latched_even_in_auto():
    e = Engagement("ardupilot", auto=True)
    e.step(0.0, Heartbeat(True, GUIDED, 0.0), was_streaming=False)
    acts, ev = e.step(0.1, Heartbeat(True, HOLD, 0.1), was_streaming=True)
    assert e.state == "override" and not e.streaming and [x.kind for x in ev] == ["override"]
    for t in (1.0, 2.0, 5.0):                                   # never switches back by itself
        assert e.step(t, Heartbeat(True, HOLD, t), was_streaming=False)[0] == []
    e.step(6.0, Heartbeat(True, GUIDED, 6.0), was_streaming=False)      # the operator re-engages
    assert e.state == "engaged"


def test_disarm_while_streaming_is_an_override():
    e = Engagement("ardupilot", auto=True)
    e.step(0.0, Heartbeat(True, GUIDED, 0.0), was_streaming=False)
    e.step(0.1, Heartbeat(False, GUIDED, 0.1), was_streaming=True)
    assert e.state == "override"


def test_mode_change_after_a_link_loss_is_a_failsafe_and_auto_reengages():
    """PX4 leaves OFFBOARD by itself when our stream stops (link cut): not the operator."""
    e = Engagement("px4", auto=True, heartbeat_timeout_s=3.0, prestream_s=1.0)
    e.step(0.0, Heartbeat(True, OFFBOARD, 0.0), was_streaming=False)
    assert e.state == "engaged"
    _, ev = e.step(4.0, Heartbeat(True, OFFBOARD, 0.0), was_streaming=True)      # heartbeat 4 s old
    assert e.state == "waiting" and [x.kind for x in ev] == ["link"]
    acts, ev = e.step(5.0, Heartbeat(True, PX4_HOLD, 5.0), was_streaming=False)
    assert e.state == "engaging" and acts == [] and e.proof_of_life                  # stream first
    acts, _ = e.step(6.1, Heartbeat(True, PX4_HOLD, 6.1), was_streaming=False)
    assert _kinds(acts) == ["guided"]


def test_mode_names_and_guided_test():
    assert is_guided("ardupilot", 15) and not is_guided("ardupilot", 4)
    assert is_guided("px4", OFFBOARD) and not is_guided("px4", PX4_HOLD)
    assert mode_name("px4", PX4_HOLD) == "AUTO.LOITER" and mode_name("ardupilot", 4) == "HOLD"
