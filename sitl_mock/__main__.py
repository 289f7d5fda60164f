"""`python -m sitl_mock TEAM_CONFIG ...` is `usv-intercept mock TEAM_CONFIG ...`."""

import sys

from mav_bridge.cli import main

sys.exit(main(["mock", *sys.argv[1:]]))
