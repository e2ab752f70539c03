"""The progress bar of the long ``rads`` commands: tqdm on a terminal's stderr, silent otherwise."""

from __future__ import annotations

import sys


def progress_bar(total: int | None, stream=None, quiet: bool = False, desc: str = "[sweep]", unit: str = "setting"):
    """A tqdm bar over ``total`` ``unit``s on ``stream`` (default stderr); ``total`` None counts without an end.

    Silent when ``quiet`` (``--json``) or when ``stream`` is no terminal (piped, redirected to a file).
    """
    from tqdm import tqdm

    stream = sys.stderr if stream is None else stream
    return tqdm(total=total, unit=unit, desc=desc, file=stream, dynamic_ncols=True,
                disable=quiet or not stream.isatty())


def step(bar):
    """A callback for a library core's ``progress``: one more unit done per call (its arguments ignored)."""
    def advance(*_done) -> None:
        bar.update(1)

    return advance
