"""The estimator families the harness knows, and which one a case or an `estimator` belongs to.

Adding a family is one line here and one room behind harness/core/family.py's protocol.
"""
from __future__ import annotations

from typing import Any

from .core.family import Family
from .estimators.family import FAMILY as ESTIMATORS
from .samplers.family import FAMILY as SAMPLERS
from .transport.family import FAMILY as TRANSPORT

FAMILIES: tuple[Family, ...] = (ESTIMATORS, TRANSPORT, SAMPLERS)
_BY_ESTIMATOR = {e: f for f in FAMILIES for e in f.estimators}
_BY_NAME = {f.name: f for f in FAMILIES}


def family_named(estimator: Any) -> Family | None:
    """The family whose cases have this `estimator`, or None."""
    return _BY_ESTIMATOR.get(estimator) if isinstance(estimator, str) else None


def family_of(case: Any) -> Family:
    """The family a case belongs to (its `family`: cases of values, say, are parsed by no
    family but examined as integrals are)."""
    return _BY_NAME[case.family]
