"""`python -m mav_bridge daemon ...`: the boat-side commands, without the lab."""

import sys

from .cli import main

sys.exit(main())
