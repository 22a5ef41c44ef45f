"""One run of the harness: the pipeline's stages (harness/pipeline.py) on an executor, then
the run's JSON. The CLI, the pytest plugin and the tests all come through `run`, so
built-in suites and user files take exactly the same path.
"""
from __future__ import annotations

import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any, Callable

from . import results
from .core.device import Device
from .core.errors import HarnessError
from .core.verdicts import Check, LostCase
from .estimators.run import DEFAULT_SEED
from .executors import InProcess
from .pipeline import DEFAULT_ALPHA, build_all, decide_all, load, with_truths


def run(targets: list[str], *, trials: int | None = None, seed: int = DEFAULT_SEED, alpha: float = DEFAULT_ALPHA,
        device: Device | None = None, progress: Callable[..., None] | None = None,
        command: list[str] | None = None, executor=None,
        sequential: bool = False) -> dict[str, Any]:
    """`executor` (harness.executors: InProcess, LocalPool, DaskPool) says where the cases run;
    by default in this process, one after the other. Any executor gives the same numbers.
    `sequential` (in-process only) stops each case whose family allows it once its decision is clear.
    `progress(done, total, label)` hears the cases done (harness/progress.py's Bar takes it)."""
    if executor is None or isinstance(executor, InProcess):
        executor = InProcess(sequential)
    elif sequential:
        raise HarnessError("--sequential runs in this process: its batches depend on what the earlier ones "
                           "showed; drop --workers / --scheduler / --case-timeout, or --sequential")
    t0 = time.perf_counter()
    loaded = load(targets)
    device = device or Device()
    # builds (PoCL threads, two at a time: two cores) while the truths are derived; with workers,
    # this fills the disk caches (builds, truths) they load from
    with ThreadPoolExecutor(max_workers=1) as ex:
        builds = ex.submit(build_all, device, [p.case for p in loaded])
        prepared = with_truths(loaded)
        builds.result()
    with executor:
        verdicts = executor.verdicts(device, prepared, targets, seed, trials, alpha / max(1, 2 * len(prepared)),
                                     progress)
    # a case that did not finish fails; the cases that agree with it are not compared with it
    gone = {v.case.id: v for v in verdicts if isinstance(v, LostCase)}
    kept = decide_all([v for v in verdicts if not isinstance(v, LostCase)], alpha)
    kept = [replace(v, checks=v.checks + (Check("agreement", "fail", None, f"not compared: {v.run.case.agrees_with!r} "
                                                 f"did not finish ({gone[v.run.case.agrees_with].reason})"),))
            if v.run.case.agrees_with in gone else v for v in kept]
    it = iter(kept)
    verdicts = [v if isinstance(v, LostCase) else next(it) for v in verdicts]
    info = dict(device.info)
    if not isinstance(executor, InProcess):
        info["executor"] = getattr(executor, "name", type(executor).__name__)
    return results.run_json(verdicts, seed=seed, alpha=alpha, device=info,
                            command=command or ["python", "-m", "harness", *sys.argv[1:]],
                            targets=targets, case_targets={p.case.id: p.target for p in prepared},
                            seconds=time.perf_counter() - t0,
                            sequential=sequential)
