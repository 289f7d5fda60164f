"""The team file's ``[autopilot_params]`` table: the parameters the tools set on every autopilot.

One table for what our tools write into an autopilot's parameter list, by the autopilot's own names
(ArduPilot: ``WP_SPEED``, ``ATC_ACCEL_MAX``, ...), so a team file says once how its hulls are tuned:

```toml
[autopilot_params]
WP_SPEED = 8.0          # m/s, the Rover's speed limit in GUIDED
ATC_ACCEL_MAX = 1.0     # m/s^2
```

``usv-intercept demo/faults --backend sitl`` sets them on every SITL with PARAM_SET and waits for the
PARAM_VALUE echo. A name is what MAVLink's PARAM_SET can carry (1 to 16 characters: capital letters,
digits, ``_``); a value is a finite number (sent as a float, as PARAM_SET carries it).
"""

from __future__ import annotations

import math
import re

from ..errors import ConfigError

__all__ = ["TABLE", "load_autopilot_params", "PARAM_NAME"]

TABLE = "autopilot_params"
#: a MAVLink parameter id: at most 16 characters; ArduPilot and PX4 use capitals, digits and _
PARAM_NAME = re.compile(r"[A-Z][A-Z0-9_]{0,15}")


def load_autopilot_params(doc: dict, path) -> dict[str, float]:
    """Remove and check ``[autopilot_params]`` from a parsed team file; ``{name: value}`` ({} if absent).

    >>> load_autopilot_params({"autopilot_params": {"WP_SPEED": 8}}, "team.toml")
    {'WP_SPEED': 8.0}
    >>> load_autopilot_params({}, "team.toml")
    {}
    """
    table = doc.pop(TABLE, None)
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise ConfigError("must be a table of NAME = number", file=path, key=TABLE, value=table)
    out = {}
    for name, value in table.items():
        if not PARAM_NAME.fullmatch(name):
            raise ConfigError("not an autopilot parameter name (1-16 characters: capitals, digits, _)",
                              file=path, key=f"{TABLE}.{name}", value=name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError("must be a finite number", file=path, key=f"{TABLE}.{name}", value=value)
        out[name] = float(value)
    return out
