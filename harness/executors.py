"""Where a run's work goes: this process (the default), local worker processes, or a Dask cluster.

The unit of work is a `Task`: one of a case's units (its family's `units`: chunks
[first, first + n) of an integral or walk case, or a whole render). A task is small and
picklable (the targets, a case id, a unit, the seed); the worker loads and caches the cases and
truths itself (pipeline.load, with_truths) and its own OpenCL device, and sends back the unit's output. A
unit's output is a function of (seed, case, unit) alone (counter-based streams), so the host,
joining a case's outputs in unit order, examines exactly the numbers an in-process run would:
the split into units, the number of workers and which worker ran what do not change a bit.

Units are sized from the case alone, never from the number of workers. Results are keyed by
(case, first): a unit re-run after its worker died, or computed twice, is counted once. A case
whose work has not come back `case_timeout` seconds after its first unit was handed out is
ended: OpenCL cannot cancel a running kernel, so the workers running it are killed and replaced,
the case is reported as failed, and the run goes on.
"""
from __future__ import annotations

import os
import pickle
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from .core.device import Device
from .core.errors import EXIT_BAD_INPUT, HarnessError
from .core.verdicts import lost
from .families import family_of
from .pipeline import examine_case, examine_units, join_units, load, with_truths

DEFAULT_CASE_TIMEOUT = 900.0     # seconds; with --workers / --scheduler, or asked for explicitly
MAX_LOSSES = 3                   # a batch whose worker died this often fails its case
# Test hooks, read by the workers: "case-id=seconds,..." makes each batch of those cases sleep
# first (a negative number: forever), and a directory where a sleeping worker writes its pid.
SLEEP_ENV = "MC_HARNESS_TEST_SLEEP"
PID_DIR_ENV = "MC_HARNESS_TEST_PID_DIR"


class ExecutorError(HarnessError):
    exit_code = EXIT_BAD_INPUT


@dataclass(frozen=True)
class Task:
    targets: tuple[str, ...]
    case_id: str
    first: int          # the unit (harness/core/family.py): first chunk, or 0 for a whole render
    n: int              # chunks, or 0
    seed: int

    @property
    def key(self) -> tuple[str, int]:
        return (self.case_id, self.first)


# ---------------------------------------------------------------- the worker side

_STATE: dict[str, Any] = {"device": None, "prepared": {}}
_LOCK = threading.Lock()


def _device():
    if _STATE["device"] is None:
        _STATE["device"] = Device()
    return _STATE["device"]


def _prepared(targets: tuple[str, ...]) -> dict:
    got = _STATE["prepared"].get(targets)
    if got is None:
        # the host validated the run: rebuild its cases and truths, refuse nothing new
        got = _STATE["prepared"][targets] = {p.case.id: p for p in with_truths(load(list(targets)), False)}
    return got


def _test_sleep(case_id: str) -> None:
    spec = os.environ.get(SLEEP_ENV)
    if not spec:
        return
    for item in spec.split(","):
        cid, _, secs = item.rpartition("=")
        if cid == case_id:
            d = os.environ.get(PID_DIR_ENV)
            if d:
                with open(os.path.join(d, f"{os.getpid()}"), "w") as f:
                    f.write(case_id)
            s = float(secs)
            while s < 0:
                time.sleep(3600)
            time.sleep(s)


def execute(task: Task):
    """Run one task in this process (a worker): its unit's output."""
    with _LOCK:
        p = _prepared(task.targets)[task.case_id]
        _test_sleep(task.case_id)
        return family_of(p.case).run_unit(_device(), p, (task.first, task.n), task.seed)


def _portable(e: BaseException) -> BaseException:
    try:
        pickle.loads(pickle.dumps(e))
        return e
    except Exception:
        return RuntimeError(f"{type(e).__name__}: {e}")


def _worker_main(conn) -> None:
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # the host handles Ctrl-C and ends us
    try:
        _device()
    except BaseException as e:
        conn.send(("error", None, _portable(e), traceback.format_exc()))
        return
    conn.send(("ready", None, os.getpid(), ""))
    while True:
        try:
            task = conn.recv()
        except EOFError:
            return
        if task is None:
            return
        try:
            conn.send(("ok", task.key, execute(task), ""))
        except BaseException as e:
            conn.send(("error", task.key, _portable(e), traceback.format_exc()))


# ---------------------------------------------------------------- executors

class InProcess:
    """Today's behaviour: every case in this process, one after the other; `sequential` runs
    each integral and walk case in growing batches until its decision is clear (sequential.py)."""
    name = "in-process"

    def __init__(self, sequential: bool = False):
        self.sequential = sequential

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def verdicts(self, device, prepared, targets, seed, trials, case_alpha, progress=None) -> list:
        out = []
        for i, p in enumerate(prepared):
            # progress (harness/progress.py): cases done, fractional within the running one
            cb = (lambda f, i=i, label=p.case.id: progress(i + f, len(prepared), label)) if progress else None
            out.append(examine_case(device, p, seed, trials, case_alpha, cb, sequential=self.sequential))
            if progress:
                progress(i + 1, len(prepared), p.case.id)
        return out


@dataclass
class _CaseState:
    index: int
    prepared: Any
    tasks: list[Task]
    parts: dict[int, Any] = field(default_factory=dict)
    started: float | None = None
    done: bool = False


class _Distributed:
    """The host's side of any pool: plans the tasks, hands them out, keeps each (case, first
    chunk) once, enforces the case timeout, and examines each case when its records are in."""
    case_timeout: float | None

    # what a pool provides
    def _dispatch(self, task: Task) -> bool: ...            # start it now, if a worker is free
    def _poll(self, timeout: float) -> list: ...            # [(kind, task, payload)], kind ok|error|lost
    def _abandon(self, case_id: str) -> int: ...            # end its running tasks; how many
    def capacity(self) -> int: ...

    def verdicts(self, device, prepared, targets, seed, trials, case_alpha, progress=None) -> list:
        return self._gather(prepared, targets, seed, trials, case_alpha, progress, examine_units)

    def runs(self, prepared, targets, seed, progress=None) -> list:
        """Each case's joined run, not examined (a render made on workers), or its LostCase."""
        return self._gather(prepared, targets, seed, None, 0.0, progress, join_units)

    def _gather(self, prepared, targets, seed, trials, case_alpha, progress, conclude) -> list:
        targets = tuple(_portable_target(t) for t in targets)
        states: dict[str, _CaseState] = {}
        queue: deque[Task] = deque()
        for i, p in enumerate(prepared):
            tasks = [Task(targets, p.case.id, f, n, seed) for f, n in family_of(p.case).units(p, trials, case_alpha)]
            states[p.case.id] = _CaseState(i, p, tasks)
            queue.extend(tasks)
        out: list = [None] * len(prepared)
        losses: dict[tuple[str, int], int] = {}
        finished = 0

        def finish(st: _CaseState, verdict) -> None:
            nonlocal finished
            st.done = True
            out[st.index] = verdict
            finished += 1
            report(f"{st.prepared.case.id} {getattr(verdict, 'verdict', 'done')}")

        def report(label: str) -> None:
            # progress (harness/progress.py): cases done, and the running cases' units done
            if progress:
                partial = sum(len(s.parts) / len(s.tasks) for s in states.values() if not s.done and s.tasks)
                progress(finished + partial, len(prepared), label)

        while finished < len(prepared):
            while queue and not states[queue[0].case_id].done:
                if not self._dispatch(queue[0]):
                    break
                st = states[queue[0].case_id]
                if st.started is None:
                    st.started = time.monotonic()
                queue.popleft()
            while queue and states[queue[0].case_id].done:
                queue.popleft()
            wait = 0.5
            if self.case_timeout is not None:
                for st in states.values():
                    if st.started is not None and not st.done:
                        wait = min(wait, max(0.0, st.started + self.case_timeout - time.monotonic()))
            for kind, task, payload in self._poll(wait):
                st = states.get(task.case_id) if task is not None else None
                if kind == "error":
                    exc, tb = payload if isinstance(payload, tuple) else (payload, "")
                    if isinstance(exc, HarnessError) or not tb:
                        raise exc
                    where = f"on chunks [{task.first}, {task.first + task.n}) of {task.case_id!r}" if task else \
                        "starting"
                    raise RuntimeError(f"a worker failed {where}:\n{tb}") from exc
                if st is None or st.done:
                    continue            # a duplicate, or a case already ended
                if kind == "crashed":
                    finish(st, lost(st.prepared.case, payload, "worker"))
                    continue
                if kind == "lost":
                    losses[task.key] = losses.get(task.key, 0) + 1
                    if losses[task.key] >= MAX_LOSSES:
                        self._abandon(task.case_id)
                        finish(st, lost(st.prepared.case, f"its worker died {MAX_LOSSES} times running chunks "
                                        f"[{task.first}, {task.first + task.n}) (a crash in the kernel?)",
                                        "worker"))
                    else:
                        queue.appendleft(task)
                    continue
                if task.first in st.parts:
                    continue            # counted once
                st.parts[task.first] = payload
                if len(st.parts) == len(st.tasks):
                    finish(st, conclude(st.prepared, [st.parts[f] for f in sorted(st.parts)]))
                else:
                    report(task.case_id)
            if self.case_timeout is not None:
                now = time.monotonic()
                for st in states.values():
                    if st.started is not None and not st.done and now - st.started >= self.case_timeout:
                        killed = self._abandon(st.prepared.case.id)
                        finish(st, lost(st.prepared.case, f"timed out after {self.case_timeout:g} s "
                                        f"({len(st.parts)} of {len(st.tasks)} batches done; OpenCL cannot cancel a "
                                        f"running kernel, so {killed} worker process(es) running it were killed "
                                        "and replaced)"))
        return out


def _portable_target(t: str) -> str:
    """A case file as an absolute path (workers may run elsewhere in the tree); suite names as they are."""
    return os.path.abspath(t) if os.path.isfile(t) else t


@dataclass(eq=False)
class _Worker:
    proc: Any
    conn: Any
    ready: bool = False
    task: Task | None = None
    started: float = 0.0


class LocalPool(_Distributed):
    """`workers` local processes (the 'spawn' context: never forked after OpenCL is loaded), each
    with its own OpenCL context, kept for the run; the kernel build cache on disk is shared."""

    def __init__(self, workers: int, case_timeout: float | None = DEFAULT_CASE_TIMEOUT):
        import multiprocessing
        self.n = workers
        self.case_timeout = case_timeout
        self.ctx = multiprocessing.get_context("spawn")
        self.workers: list[_Worker] = []
        self.spawned = 0
        self.name = f"{workers} local worker process{'es' if workers > 1 else ''}"

    def __enter__(self):
        for _ in range(self.n):
            self.workers.append(self._spawn())
        return self

    def __exit__(self, *exc):
        for w in self.workers:
            try:
                if exc[0] is None and w.task is None:
                    w.conn.send(None)
                else:
                    w.proc.kill()       # busy in a kernel, or the run is being abandoned
            except (OSError, ValueError):
                pass
        deadline = time.monotonic() + 5
        for w in self.workers:
            w.proc.join(max(0.0, deadline - time.monotonic()))
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join()
            w.conn.close()
        self.workers = []
        return False

    def _spawn(self) -> _Worker:
        a, b = self.ctx.Pipe()
        proc = self.ctx.Process(target=_worker_main, args=(b,), daemon=True, name="mc-harness-worker")
        proc.start()
        b.close()
        self.spawned += 1
        return _Worker(proc, a)

    def pids(self) -> list[int]:
        return [w.proc.pid for w in self.workers]

    def capacity(self) -> int:
        return self.n

    def _dispatch(self, task: Task) -> bool:
        for w in self.workers:
            if w.ready and w.task is None:
                w.conn.send(task)
                w.task, w.started = task, time.monotonic()
                return True
        return False

    def _replace(self, w: _Worker) -> None:
        if w.proc.is_alive():
            w.proc.kill()
        w.proc.join()
        w.conn.close()
        i = next(i for i, x in enumerate(self.workers) if x is w)
        self.workers[i] = self._spawn()

    def _poll(self, timeout: float) -> list:
        from multiprocessing.connection import wait
        by = {}
        for w in self.workers:
            by[w.conn] = w
            by[w.proc.sentinel] = w
        events = []
        for obj in wait(list(by), timeout):
            w = by[obj]
            if not any(w is x for x in self.workers):
                continue            # replaced while handling an earlier event
            if obj is w.conn:
                try:
                    kind, key, payload, tb = w.conn.recv()
                except (EOFError, OSError):
                    kind = "dead"
                if kind == "ready":
                    w.ready = True
                    continue
                if kind in ("ok", "error"):
                    task, w.task = w.task, None
                    events.append((kind, task, payload if kind == "ok" else (payload, tb)))
                    continue
            # the process ended (killed, crashed): its task goes back to the queue
            w.proc.join(1.0)
            if w.task is not None:
                events.append(("lost", w.task, None))
            elif not w.ready:
                raise ExecutorError("a local worker process ended before it was ready "
                                    f"(exit code {w.proc.exitcode})")
            self._replace(w)
        return events

    def _abandon(self, case_id: str) -> int:
        killed = 0
        for w in list(self.workers):
            if w.task is not None and w.task.case_id == case_id:
                self._replace(w)
                killed += 1
        return killed


class DaskPool(_Distributed):
    """A Dask distributed cluster at `address` (the optional extra mc-harness[dask]). Each of its
    worker processes keeps one OpenCL device; at most two batches per worker thread are
    outstanding, so a case's clock starts about when its first batch does."""

    def __init__(self, address: str, case_timeout: float | None = DEFAULT_CASE_TIMEOUT):
        try:
            import distributed
        except ImportError:
            raise ExecutorError("--scheduler needs Dask's distributed scheduler, which is not installed; "
                                "install the optional extra: pip install 'mc-harness[dask]'") from None
        self.distributed = distributed
        self.address = address
        self.case_timeout = case_timeout
        self.client = None
        self.futures: dict[Any, Task] = {}
        self.name = f"Dask scheduler {address}"

    def __enter__(self):
        try:
            self.client = self.distributed.Client(self.address, timeout="30s")
        except (OSError, TimeoutError) as e:
            raise ExecutorError(f"--scheduler {self.address}: cannot connect ({e})") from None
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            if self.futures:
                self.client.cancel(list(self.futures))
            self.client.close()
        return False

    def capacity(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def _dispatch(self, task: Task) -> bool:
        if len(self.futures) >= 2 * self.capacity():
            return False
        fut = self.client.submit(execute, task, pure=False, key=f"mc-harness-{task.case_id}-{task.first}-{id(task)}")
        self.futures[fut] = task
        return True

    def _poll(self, timeout: float) -> list:
        if not self.futures:
            time.sleep(timeout)
            return []
        try:
            done, _ = self.distributed.wait(list(self.futures), timeout=max(timeout, 0.01),
                                            return_when="FIRST_COMPLETED")
        except TimeoutError:
            return []
        events = []
        for fut in done:
            task = self.futures.pop(fut)
            if fut.status == "finished":
                events.append(("ok", task, fut.result()))
            elif fut.status == "error":
                e = fut.exception()
                if type(e).__name__ == "KilledWorker":
                    events.append(("crashed", task, f"Dask lost the workers running chunks [{task.first}, "
                                   f"{task.first + task.n}) too often ({e})"))
                else:
                    events.append(("error", task, e))
            else:
                events.append(("lost", task, None))
        return events

    def _abandon(self, case_id: str) -> int:
        mine = [f for f, t in self.futures.items() if t.case_id == case_id]
        keys = {f.key for f in mine}
        busy = [addr for addr, ks in self.client.processing().items() if keys & set(ks)]
        for f in mine:
            del self.futures[f]
        self.client.cancel(mine, force=True)
        if busy:
            try:
                self.client.restart_workers(busy, timeout=60, raise_for_error=False)
            except Exception:
                pass
        return len(busy)


def make(workers: int | None = None, scheduler: str | None = None, case_timeout: float | None = None):
    """The executor the flags ask for. --case-timeout without --workers or --scheduler runs one
    worker process, since only a separate process can be ended when its kernel hangs."""
    if workers and scheduler:
        raise ExecutorError("give --workers or --scheduler, not both")
    if scheduler:
        return DaskPool(scheduler, DEFAULT_CASE_TIMEOUT if case_timeout is None else case_timeout)
    if workers:
        return LocalPool(workers, DEFAULT_CASE_TIMEOUT if case_timeout is None else case_timeout)
    if case_timeout is not None:
        return LocalPool(1, case_timeout)
    return InProcess()
