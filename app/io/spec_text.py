"""The command line's colon-separated ranges, ``NAME:LOW:HIGH[:COUNT]`` (``map --x / --y``,
``--vary`` of ``map`` and ``robust``): split, and their bounds read as numbers. Each caller
checks its own names and ranges and raises its own error type."""

from __future__ import annotations


def split_spec(text, fields: int, usage: str, error: type[Exception]) -> list[str]:
    """``text`` split at ``:`` into ``fields`` parts; ``error(usage)`` if it has another
    number of parts."""
    parts = str(text).split(":")
    if len(parts) != fields:
        raise error(usage)
    return parts


def parse_bounds(what: str, low_s: str, high_s: str, error: type[Exception],
                 words: tuple[str, str] = ("LOW", "HIGH")) -> tuple[float, float]:
    """The two bounds of a range as floats; ``error`` says "WHAT: LOW and HIGH must be
    numbers, got ..." when one is not."""
    try:
        return float(low_s), float(high_s)
    except ValueError:
        raise error(f"{what}: {words[0]} and {words[1]} must be numbers, got {low_s!r}, "
                    f"{high_s!r}") from None
