"""The one error type of the guidance core."""

__all__ = ["GuidanceError"]


class GuidanceError(ValueError):
    """Bad input to the guidance core (geometry, speeds, team positions).

    A ``ValueError`` so callers that only know the standard library still catch
    it; the message always names the offending item (vertex index, key, value).
    """
