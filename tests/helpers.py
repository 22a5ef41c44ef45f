"""Helpers shared by tests of several rooms."""
import os
import subprocess
import sys

import numpy as np


def cli(*args, env=None, cwd=None):
    """`python -m harness ARGS` in a subprocess, as a user runs it."""
    e = {**os.environ, **(env or {})}
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True, env=e, cwd=cwd)


def chunk_records(x, chunk, shift):
    """The records moments.h writes for values x in chunks of `chunk`, made in NumPy."""
    d = x.reshape(-1, chunk) - shift
    return np.stack([np.full(d.shape[0], chunk, float), d.sum(1), (d ** 2).sum(1), (d ** 3).sum(1),
                     (d ** 4).sum(1), d.min(1), d.max(1), np.zeros(d.shape[0])], axis=1)


def variance_with_se(x):
    """The sample variance of x and its standard error, √((m4 − m2²)/n) from the sample's own
    central moments (no normality assumed)."""
    x = np.asarray(x, dtype=float)
    d = x - x.mean()
    m2, m4 = np.mean(d ** 2), np.mean(d ** 4)
    return float(x.var(ddof=1)), float(np.sqrt((m4 - m2 * m2) / x.size))
