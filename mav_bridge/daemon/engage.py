"""Engagement: when the daemon may command its autopilot (DESIGN sec. 4). Pure, clock given.

The daemon commands only while the autopilot is armed and in the guided mode
(ArduPilot Rover GUIDED = custom mode 15; PX4 OFFBOARD = main mode 6). With
``engage = "auto"`` (simulation) it arms and switches the mode itself, PX4
after streaming setpoints for ``prestream_s`` (PX4 refuses OFFBOARD without a
setpoint stream). With ``engage = "manual"`` (the field default) it only waits
for the operator. On PX4, while not engaged, the daemon streams zero-velocity
setpoints (:attr:`Engagement.proof_of_life`) so that OFFBOARD can be entered.

An operator who switches the autopilot out of the guided mode (or disarms)
while the daemon is streaming takes over: the daemon stops within one period,
says so, and latches ``override``: it never arms or switches mode again by
itself (in either engage mode); it engages again only when the operator puts
the autopilot back in the guided mode. A mode change seen after a link loss,
or while the daemon was not streaming (own position stale), is an autopilot
failsafe, not an operator: in auto mode the daemon engages again.

States: ``waiting`` (no autopilot heartbeat), ``standby`` (heartbeat, not
engaged; manual waits for the operator), ``engaging`` (auto: commands sent),
``engaged``, ``override`` (operator took over; latched), ``blocked`` (the daemon
may not command: with ``[fence] require`` until the autopilot's fence is known
to match the site; an armed and guided autopilot is then left alone).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .decision import Event

__all__ = [
    "Heartbeat", "Engagement", "Action", "ARDUPILOT_GUIDED", "ARDUPILOT_HOLD",
    "PX4_OFFBOARD_MAIN", "PX4_HOLD", "is_guided", "mode_name",
]

ARDUPILOT_GUIDED = 15
ARDUPILOT_HOLD = 4
PX4_OFFBOARD_MAIN = 6
PX4_AUTO_MAIN = 4
PX4_LOITER_SUB = 3
PX4_HOLD = (PX4_AUTO_MAIN << 16) | (PX4_LOITER_SUB << 24)    # 0x3040000
MAV_MODE_FLAG_SAFETY_ARMED = 128

_ARDUPILOT_ROVER_MODES = {0: "MANUAL", 1: "ACRO", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW",
                          7: "SIMPLE", 8: "DOCK", 9: "CIRCLE", 10: "AUTO", 11: "RTL", 12: "SMART_RTL",
                          15: "GUIDED", 16: "INITIALISING"}
_PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
             8: "RATTITUDE"}
_PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}


def is_guided(flavour: str, custom_mode: int) -> bool:
    """True if ``custom_mode`` of a HEARTBEAT is the guided mode of this autopilot flavour."""
    if flavour == "px4":
        return ((int(custom_mode) >> 16) & 0xFF) == PX4_OFFBOARD_MAIN
    return int(custom_mode) == ARDUPILOT_GUIDED


def mode_name(flavour: str, custom_mode: int) -> str:
    """Human name of a HEARTBEAT custom mode (for STATUSTEXT and logs)."""
    cm = int(custom_mode)
    if flavour == "px4":
        main, sub = (cm >> 16) & 0xFF, (cm >> 24) & 0xFF
        name = _PX4_MAIN.get(main, f"MAIN{main}")
        if main == PX4_AUTO_MAIN:
            name += "." + _PX4_AUTO_SUB.get(sub, str(sub))
        return name
    return _ARDUPILOT_ROVER_MODES.get(cm, f"MODE{cm}")


@dataclass(frozen=True)
class Heartbeat:
    """The autopilot's last HEARTBEAT: armed flag, custom mode, arrival time."""

    armed: bool
    custom_mode: int
    t_s: float


@dataclass(frozen=True)
class Action:
    """A command to the autopilot: ``arm``, ``guided`` (switch to the guided mode) or ``hold``."""

    kind: str


@dataclass
class Engagement:
    """The engagement state machine. Call :meth:`step` every period with the latest heartbeat.

    Parameters
    ----------
    flavour : "ardupilot" | "px4"
    auto : bool
        ``engage = "auto"`` in the team file.
    heartbeat_timeout_s : float
        No autopilot HEARTBEAT for longer: link lost.
    retry_s : float
        Auto mode: interval between repeated arm / mode commands.
    prestream_s : float
        PX4, auto mode: stream setpoints this long before asking for OFFBOARD.
    """

    flavour: str
    auto: bool
    heartbeat_timeout_s: float = 3.0
    retry_s: float = 1.0
    prestream_s: float = 1.0
    state: str = "waiting"
    engaged_by_self: bool = False
    _last_try_s: float = field(default=-1e18, repr=False)
    _engaging_since_s: float = field(default=0.0, repr=False)
    _last_mode: int | None = field(default=None, repr=False)
    _link_was_lost: bool = field(default=False, repr=False)

    @property
    def streaming(self) -> bool:
        """May the streamer send guidance setpoints now? Only while engaged."""
        return self.state == "engaged"

    @property
    def proof_of_life(self) -> bool:
        """PX4, not engaged: stream zero-velocity setpoints as the "proof of life" PX4 needs
        before it accepts OFFBOARD (from the operator, or from us in auto mode). PX4 does not
        act on setpoints outside OFFBOARD; if it did, zero velocity stops the boat."""
        return self.flavour == "px4" and self.state in ("standby", "engaging", "override")

    def step(self, now_s: float, hb: Heartbeat | None, *, was_streaming: bool,
             blocked: str | None = None) -> tuple[list[Action], list[Event]]:
        """Advance to ``now_s``. ``was_streaming``: setpoints actually went out last period.
        ``blocked``: why the daemon may not command now (None: it may).

        Returns the actions to send and the events (state changes) to report.
        """
        actions: list[Action] = []
        events: list[Event] = []
        fresh = hb is not None and now_s - hb.t_s <= self.heartbeat_timeout_s
        if not fresh:
            if self.state != "waiting":
                events.append(Event("link", "autopilot link lost: not commanding", 2))
                self._link_was_lost = True
            self.state = "waiting"
            return actions, events
        guided = is_guided(self.flavour, hb.custom_mode)
        name = mode_name(self.flavour, hb.custom_mode)
        if self._link_was_lost:
            self._link_was_lost = False
            events.append(Event("link", f"autopilot link OK ({name}, {'armed' if hb.armed else 'disarmed'})"))
            if self.state == "waiting":
                self.state = "standby"
        mode_changed = self._last_mode is not None and hb.custom_mode != self._last_mode
        self._last_mode = hb.custom_mode
        if blocked is not None:
            if self.state != "blocked":
                if self.state == "engaged":
                    events.append(Event("released", f"released ({name}): {blocked}", 3))
                self.state = "blocked"
                events.append(Event("blocked", f"not engaging: {blocked}", 3))
            return actions, events
        if self.state == "blocked":
            self.state = "standby"
            events.append(Event("unblocked", f"may engage ({name}, {'armed' if hb.armed else 'disarmed'})"))
        if hb.armed and guided:
            if self.state != "engaged":
                self.state = "engaged"
                events.append(Event("engaged", f"engaged ({name}, armed)", 5))
            return actions, events
        # fresh heartbeat, not (armed and guided)
        if self.state == "engaged":
            if was_streaming and (mode_changed or not hb.armed):
                why = f"mode {name}" if mode_changed else "disarmed"
                self.state = "override"
                self.engaged_by_self = False
                events.append(Event("override", f"operator override ({why}): released", 4))
                return actions, events
            self.state = "standby"
            events.append(Event("released", f"released ({name}, {'armed' if hb.armed else 'disarmed'})", 4))
        if self.state == "waiting":
            self.state = "standby"
            if not self.auto:
                events.append(Event("standby", f"waiting for operator: arm and {self._guided_name()} ({name})"))
        if self.state == "override" or not self.auto:
            return actions, events
        if self.state == "standby":
            self.state = "engaging"
            self._engaging_since_s = now_s
            self._last_try_s = -1e18
            events.append(Event("engaging", f"engaging: arm and {self._guided_name()}"))
        if self.state == "engaging" and now_s - self._last_try_s >= self.retry_s:
            if self.flavour == "px4" and now_s - self._engaging_since_s < self.prestream_s:
                return actions, events
            self._last_try_s = now_s
            self.engaged_by_self = True
            if self.flavour == "px4":
                if not hb.armed:
                    actions.append(Action("arm"))
                actions.append(Action("guided"))
            else:
                if not guided:
                    actions.append(Action("guided"))
                if not hb.armed:
                    actions.append(Action("arm"))
        return actions, events

    def _guided_name(self) -> str:
        return "OFFBOARD" if self.flavour == "px4" else "GUIDED"
