"""`python -m lab ...` is `usv-intercept ...`."""

import sys

from .cli import main

sys.exit(main())
