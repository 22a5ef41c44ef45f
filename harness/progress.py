"""The progress bar of long work: a run's cases, a render's paths, a calibration's seeds.

One tqdm bar on stderr, and only for a person watching: never when stderr is not a terminal
(a pipe, a file, CI's log) or when $CI is set, nor when the JSON goes to stdout (`--json -`).
The work reports through a plain callback, `progress(done, total=None, label=None)`, so the
modules doing the work never import tqdm and stay quiet when they are given none; a callback
given a line alone (`progress("seed 3/50")`) counts it as the start of the next step.
"""
from __future__ import annotations

import os
import sys
from typing import Callable, TextIO

# how each command's bar reads: run counts cases (fractional within a case), render paths
FORMATS = {
    "case": "{desc}{percentage:3.0f}%|{bar}| {n:.1f}/{total_fmt} cases [{elapsed}<{remaining}{postfix}]",
    "path": "{desc}{percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} paths [{elapsed}<{remaining}, {rate_fmt}]",
    "step": "{desc}{percentage:3.0f}%|{bar}| {n:.0f}/{total_fmt} [{elapsed}<{remaining}{postfix}]",
}


def wanted(json_path=None, stream: TextIO | None = None) -> bool:
    """Whether a bar is shown: stderr a terminal, not CI, the JSON not on stdout."""
    stream = stream or sys.stderr
    if os.environ.get("CI") or str(json_path) == "-":
        return False
    try:
        return stream.isatty()
    except (AttributeError, ValueError):     # a closed or replaced stream
        return False


def _columns(stream: TextIO) -> int:
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return 0


class Bar:
    """A bar over `total` units (case, path or step); call it with what is done so far. The bar
    appears at the first call, so its clock and rate leave out the loading and the builds."""

    def __init__(self, desc: str, unit: str, total: float | None = None, stream: TextIO | None = None):
        self.desc, self.unit, self.total, self.stream = desc, unit, total, stream or sys.stderr
        self._t = None
        self._steps = 0

    def _open(self):
        from tqdm import tqdm
        # a terminal that reports no size (a bare pty, `script` without a terminal) gets no bar
        # at all from tqdm: give it one of 100 × 20
        sized = _columns(self.stream) > 0
        return tqdm(total=self.total, desc=f"{self.desc}: " if self.desc else "", unit=self.unit, file=self.stream,
                    unit_scale=self.unit == "path", dynamic_ncols=sized, ncols=None if sized else 100,
                    nrows=None if sized else 20, leave=False, bar_format=FORMATS[self.unit])

    def __call__(self, done: float | str, total: float | None = None, label: str | None = None) -> None:
        if isinstance(done, str):          # a step announced as a line ("seed 3/50"): see step
            self.step(done)
            return
        if total is not None:
            self.total = total
        t = self._t = self._t or self._open()
        if self.total != t.total:
            t.total = self.total
        if label is not None:
            t.set_postfix_str(label, refresh=False)
        done = min(done, t.total) if t.total else done
        if done >= t.n:
            t.update(done - t.n)           # tqdm throttles redraws (mininterval)
        else:
            t.n = done                     # a case re-run from its start: redraw at once
            t.refresh()

    def step(self, label: str) -> None:
        """For work that announces each step as a line ("seed 3/50"): the steps before it are done."""
        self(self._steps, label=label)
        self._steps += 1

    def close(self) -> None:
        if self._t is not None:
            self._t.close()                # leave=False: the line is cleared, as the summary follows

    def __enter__(self) -> "Bar":
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False


class _Silent:
    def __call__(self, *a, **k) -> None:
        pass

    def step(self, label: str) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> "_Silent":
        return self

    def __exit__(self, *exc) -> bool:
        return False

    def __bool__(self) -> bool:            # `progress=bar or None`: the work skips its reporting
        return False


def bar(desc: str, unit: str, total: float | None = None, json_path=None) -> Bar | _Silent:
    """A Bar when one is wanted, else a silent stand-in (falsy) with the same methods."""
    return Bar(desc, unit, total) if wanted(json_path) else _Silent()


def fraction(progress: Callable | None, total: float) -> Callable[[float], None] | None:
    """A callback of the fraction done (what renders and cases report) onto `total` units."""
    return (lambda f: progress(f * total, total)) if progress else None
