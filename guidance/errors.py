"""The one error type of the guidance core, and the input checks every module shares.

Every public function of ``guidance`` that takes speeds checks them with
``check_speeds`` (or ``speed_ratio``), every step, horizon or length with
``check_positive`` and every tolerance with ``check_nonneg``, so a bad value
gets the same message wherever it enters.
"""

from __future__ import annotations

import math

__all__ = ["GuidanceError", "check_positive", "check_nonneg", "check_speeds", "speed_ratio"]


class GuidanceError(ValueError):
    """Bad input to the guidance core (geometry, speeds, team positions).

    A ``ValueError`` so callers that only know the standard library still catch
    it; the message always names the offending item (vertex index, key, value).
    """


def check_positive(value, name: str, where: str) -> float:
    """``value`` as a float, finite and > 0; otherwise a GuidanceError naming ``where: name``.

    >>> check_positive(0.5, "dt", "run")
    0.5
    >>> check_positive(0, "dt", "run")
    Traceback (most recent call last):
    ...
    guidance.errors.GuidanceError: run: dt must be finite and > 0, got 0
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise GuidanceError(f"{where}: {name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise GuidanceError(f"{where}: {name} must be finite and > 0, got {value!r}")
    return v


def check_nonneg(value, name: str, where: str) -> float:
    """``value`` as a float, finite and >= 0; otherwise a GuidanceError naming ``where: name``.

    >>> check_nonneg(0, "delta_m", "paper_law")
    0.0
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise GuidanceError(f"{where}: {name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v >= 0.0):
        raise GuidanceError(f"{where}: {name} must be finite and >= 0, got {value!r}")
    return v


def check_speeds(v_r, v_i, where: str = "speeds") -> tuple[float, float]:
    """(v_r, v_i) as floats: the boats' and the intruder's maximum speeds (m/s), finite and > 0.

    >>> check_speeds(3, 4.2)
    (3.0, 4.2)
    >>> check_speeds(3.0, float("inf"))
    Traceback (most recent call last):
    ...
    guidance.errors.GuidanceError: speeds: v_i must be finite and > 0, got inf
    """
    try:
        vr, vi = float(v_r), float(v_i)
    except (TypeError, ValueError):
        raise GuidanceError(f"{where}: v_r={v_r!r}, v_i={v_i!r} must be numbers") from None
    if not (math.isfinite(vr) and vr > 0.0):
        raise GuidanceError(f"{where}: v_r must be finite and > 0, got {v_r!r}")
    if not (math.isfinite(vi) and vi > 0.0):
        raise GuidanceError(f"{where}: v_i must be finite and > 0, got {v_i!r}")
    return vr, vi


def speed_ratio(v_r, v_i, where: str = "speeds") -> float:
    """k = V_R / V_I after ``check_speeds`` (not capped: the certified law caps it at 1 itself).

    >>> speed_ratio(3.0, 6.0)
    0.5
    """
    vr, vi = check_speeds(v_r, v_i, where)
    return vr / vi
