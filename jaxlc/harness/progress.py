"""Progress bars of the long stages, on stderr (a saved stdout log keeps only the stage
lines), shown by process 0 alone."""

from __future__ import annotations

import sys

from jaxlc.harness import hosts


def bar(total: int, initial: int = 0, unit: str = "chunk"):
    """A tqdm bar on stderr, or None on the other processes (callers test for None)."""
    if not hosts.is_primary():
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit=unit, dynamic_ncols=True, file=sys.stderr)
