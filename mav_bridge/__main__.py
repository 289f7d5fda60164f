"""`python -m mav_bridge ...` is `usv-intercept ...`."""

import sys

from .cli import main

sys.exit(main())
