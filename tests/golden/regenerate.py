"""Write this machine's golden fingerprints into tests/golden/fingerprints.toml, after a change
meant to alter the bits (name it in the commit) or to add this platform's set. Prints what
changed. When this platform's set changed, the other platforms' sets are stale (the same change
alters their bits too) and are dropped: regenerate on those machines to add them again.

    python -m tests.golden.regenerate          this platform's set; the others kept unless stale
    python -m tests.golden.regenerate --only   this platform's set alone
"""
from __future__ import annotations

import argparse

from harness.core.atomic import write_atomic
from harness.core.device import Device

from . import fingerprints as F


def main(argv: list[str] | None = None) -> int:
    a = argparse.ArgumentParser(prog="python -m tests.golden.regenerate", description=__doc__.splitlines()[0])
    a.add_argument("--only", action="store_true", help="keep this platform's set alone")
    args = a.parse_args(argv)
    device = Device()
    plat, now = F.platform(device), F.compute(device)
    table = F.load_table() if F.TABLE.exists() else []
    mine = F.entry_for(table, plat)
    changed = F.changes(mine["fingerprints"], now) if mine else []
    others = [e for e in table if e is not mine]
    if mine is None:
        print(f"a new platform ({plat['opencl_device']}): its set added beside {len(others)} other(s)")
    for line in changed:
        print(line)
    if mine is not None and not changed:
        print("no fingerprint changed")
    if args.only or changed:
        if others:
            print(f"{len(others)} other platform set(s) dropped: regenerate on those machines")
        others = []
    write_atomic(F.TABLE, F.table_text([*others, {"platform": plat, "fingerprints": now}]))
    print(F.TABLE)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
