"""The progress bar of ``eyehand run`` and ``eyehand sweep``: tqdm on stderr, with rate and time left."""

from __future__ import annotations

import shutil
import sys

from tqdm import tqdm


def progress_bar(*, total: float, enabled: bool, **options) -> tqdm:
    """A tqdm bar on stderr, shown only when asked for and stderr is a terminal (scripts and logs get none),
    as wide as the terminal (80 columns where it does not say)."""
    size = shutil.get_terminal_size((80, 24))  # tqdm would take 0 x 0 from a terminal that states no size
    return tqdm(total=total, disable=not (enabled and sys.stderr.isatty()), file=sys.stderr, ncols=size.columns,
                nrows=size.lines, leave=True, **options)
