"""The progress bar of ``eyehand run`` and ``eyehand sweep``: tqdm on stderr, with rate and time left."""

from __future__ import annotations

import sys

from tqdm import tqdm


def progress_bar(*, total: float, enabled: bool, **options) -> tqdm:
    """A tqdm bar on stderr, shown only when asked for and stderr is a terminal (scripts and logs get none)."""
    return tqdm(total=total, disable=not (enabled and sys.stderr.isatty()), file=sys.stderr, dynamic_ncols=True,
                leave=True, **options)
