"""Rewrite tests/golden/fingerprints.toml from this checkout on this machine, after a change
that is meant to alter the bits (a new sampling order, another PoCL); name the change in the
commit. Prints which goldens changed.

    python -m tests.golden.regenerate
"""
from __future__ import annotations

from harness.core.atomic import write_atomic
from harness.core.device import Device

from . import fingerprints as F


def main() -> int:
    device = Device()
    now = F.compute(device)
    if F.TABLE.exists():
        old = F.load_table()
        if old.get("platform") != F.platform(device):
            print("the platform differs from the table's: every fingerprint is rewritten for this one")
        for line in F.changes(old.get("fingerprints", {}), now) or ["no fingerprint changed"]:
            print(line)
    write_atomic(F.TABLE, F.table_text(F.platform(device), now))
    print(F.TABLE)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
