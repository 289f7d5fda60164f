"""Polling helper shared by the loopback tests: wait on an outcome, with a generous bound."""

import time


def wait_for(pred, timeout_s, what, *, poll_s=0.02):
    """Return the first truthy ``pred()``; AssertionError naming ``what`` after ``timeout_s`` wall seconds."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
