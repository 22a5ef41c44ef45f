"""Scaling of the local executor: trials per second in-process and with 1 and 2 worker
processes on a few built-in cases, and the round trip of a small batch (8 chunks).
Run: PYTHONPATH=. .venv/bin/python docs/measure_executors.py"""
import sys
import time

from harness import executors, session
from harness.executors import InProcess, LocalPool, Task
from harness.core.device import Device

CASES = {"integrals": ["uniform-smooth", "secondary-smooth-16", "mis-balance"],
         "walks": ["walk-const-0.9-roulette", "walk-separable-next-event"]}
TRIALS = int(sys.argv[1]) if len(sys.argv) > 1 else 1 << 25
ROUNDS = 5


def main():
    device = Device()
    targets = list(CASES)
    every = session.prepare(targets)
    ids = {c for cs in CASES.values() for c in cs}
    prepared = [p for p in every if p.case.id in ids] or every[:5]
    print("cases:", [p.case.id for p in prepared], "trials each:", TRIALS)
    session.build_all(device, [p.case for p in prepared])
    pools = {"in-process": InProcess(), "1 worker": LocalPool(1, None), "2 workers": LocalPool(2, None)}
    best = {}
    for ex in pools.values():
        ex.__enter__()
        ex.verdicts(device, prepared, targets, 1, 1 << 20, 0.001)       # warm: workers ready, caches loaded
    for rnd in range(ROUNDS):             # alternating, best of ROUNDS: a slow spell hits all alike
        for name, ex in pools.items():
            t0 = time.perf_counter()
            ex.verdicts(device, prepared, targets, 2 + rnd, TRIALS, 0.001)
            best[name] = min(best.get(name, 1e9), time.perf_counter() - t0)
    for name, dt in best.items():
        print(f"{name:12s} {dt:7.2f} s  {TRIALS * len(prepared) / dt / 1e6:8.1f} M trials/s", flush=True)
    ex = pools["1 worker"]
    p = prepared[0]
    from harness.estimators.run import chunk_records
    for rnd in range(3):
        t = [Task(tuple(targets), p.case.id, 8 * i, 8, 3) for i in range(200)]
        t0 = time.perf_counter()
        for task in t:
            assert ex._dispatch(task)
            while not ex._poll(1.0):
                pass
        rt = (time.perf_counter() - t0) / len(t)
        t0 = time.perf_counter()
        for task in t:
            chunk_records(device, p.case, p.truth, task.first, 8, 3)
        local = (time.perf_counter() - t0) / len(t)
        print(f"small batch (8 chunks = 32768 trials of {p.case.id}): round trip {rt * 1e3:.2f} ms, "
              f"in-process {local * 1e3:.2f} ms, overhead {(rt - local) * 1e3:.2f} ms", flush=True)
    for ex in pools.values():
        ex.__exit__(None, None, None)

if __name__ == "__main__":
    main()
