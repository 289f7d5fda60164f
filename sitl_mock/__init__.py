"""Mock world for usv-intercept: boat autopilots (ArduPilot Rover boat / PX4), radio hub, intruder actor."""
