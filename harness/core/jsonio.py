"""Numbers in the run's JSON, which has no infinities or NaN, and the JSON text itself."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def number(x: float | None) -> float | str | None:
    """A float for the JSON: infinities as the strings "inf" / "-inf", NaN as null."""
    if x is None:
        return None
    x = float(x)
    if math.isnan(x):
        return None
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x


def read_number(x: Any) -> float:
    """The inverse of `number` for readers of the JSON: "inf"/"-inf" to infinities, null to nan."""
    if x is None:
        return math.nan
    if isinstance(x, str):
        return math.inf if x == "inf" else -math.inf if x == "-inf" else math.nan
    return float(x)


def dumps(result: dict[str, Any]) -> str:
    return json.dumps(result, indent=1, allow_nan=False) + "\n"


def load(path: Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text(encoding="utf-8"))
