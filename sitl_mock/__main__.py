"""`python -m sitl_mock TEAM_CONFIG ...` is `usv-intercept mock TEAM_CONFIG ...`."""

import sys

from mav_bridge.cli import dispatch

sys.exit(dispatch(["mock", *sys.argv[1:]],
                  {"mock": ("sitl_mock.cli", "run the mock world: autopilots, radio hub, intruder actor")},
                  "python -m sitl_mock"))
