"""Atomic writes: a reader, or an interrupted run, never sees a half-written file. Part of
the shared core, so that any module can write results without importing the result schema."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable

_UMASK = os.umask(0)
os.umask(_UMASK)


def replace_atomic(path: Path, write: Callable[[str], None]) -> None:
    """write(tmp) to a temporary file beside the target (same suffix: image writers choose the
    format by it), then rename it into place; on any failure the target is untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)       # mkstemp's 0600 would hide a report from its readers
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_atomic(path: Path, text: str) -> None:
    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    replace_atomic(path, write)
