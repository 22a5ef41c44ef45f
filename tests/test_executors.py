"""Executors: the same numbers in-process, in local worker processes and on a Dask cluster;
batches re-run when a worker dies, counted once; a hung kernel ends its case, not the run."""
import json
import os
import signal
import threading
import time

import numpy as np
import pytest

from harness import executors, pipeline, session
from harness.estimators import family as estimators_family
from harness.estimators.family import batch_chunks
from harness.executors import LocalPool

DASK_OPTIONAL = "Dask is optional: pip install 'mc-harness[dask]'"

CASES = """
[[case]]
id = "ex-uniform"
estimator = "uniform"
integrand = "exp(-x)*sin(3*x) + x**2"
trials = 1048576

[[case]]
id = "ex-stratified-double"
estimator = "stratified"
integrand = "x*x + x*y"
strata = 16
precision = "double"
trials = 524288

[[case]]
id = "ex-importance"
estimator = "importance"
integrand = "exp(-x)*sin(3*x) + x**2"
pdf = "0.5 + x"
sample = "sqrt(0.25 + 2*u) - 0.5"
samples = 4
trials = 524288

[[case]]
id = "ex-walk-collision"
estimator = "walk"
source = "x"
kernel = "y"
at = 0.7
method = "collision"
survival = "0.5"
sampling = { pdf = "2*y", sample = "sqrt(u)" }
trials = 524288

[[case]]
id = "ex-walk-roulette"
estimator = "walk"
source = "1"
kernel = "0.6"
at = 0.3
method = "roulette"
survival = "0.8"
trials = 524288
"""

# timing, and where the work ran, may differ; every statistic must not
TIMES = {"seconds", "trials_per_second", "efficiency", "seconds_per_walk", "steps_per_second"}


def numbers(result: dict) -> list[dict]:
    return [{k: v for k, v in c.items() if k not in TIMES} for c in result["cases"]]


@pytest.fixture(scope="module")
def case_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("ex") / "cases.toml"
    p.write_text(CASES)
    return str(p)


@pytest.fixture
def small_batches(monkeypatch):
    """Batches of 8-64 chunks, so every case splits into several (the host chooses them)."""
    monkeypatch.setattr(estimators_family, "BATCH_DRAWS", 1 << 18)


@pytest.fixture(scope="module")
def in_process(case_file, device):
    return session.run([case_file], seed=7, device=device)


def test_batches_depend_on_the_case_alone(case_file):
    ps = pipeline.prepare([case_file])
    for p in ps:
        units = estimators_family.FAMILY.units(p, None, 0.001)
        assert units[0][0] == 0 and all(a + n == b for (a, n), (b, _) in zip(units, units[1:]))
        for _, n in units[:-1]:
            assert n % 8 == 0
    walk = next(p for p in ps if p.case.id == "ex-walk-roulette")
    uni = next(p for p in ps if p.case.id == "ex-uniform")
    assert batch_chunks(walk.case, walk.truth, 1 << 20) < batch_chunks(uni.case, uni.truth, 1 << 20)


def test_records_of_any_split_join_to_the_same_bytes(case_file, device):
    """The property every executor rests on, in this process: chunk records of uneven batches,
    joined in any arrival order, give moments identical to the byte to one launch's."""
    from harness.estimators.records import ChunkRecords, case_run
    from harness.estimators.run import chunk_records, run_case
    for p in pipeline.prepare([case_file]):
        whole = run_case(device, p.case, p.truth, 1 << 18, 11)
        n = whole.trials // 4096
        cuts = [0, 8, 13, 40, n]
        parts = [chunk_records(device, p.case, p.truth, a, b - a, 11) for a, b in zip(cuts, cuts[1:])]
        joined = case_run(p.case, p.truth, ChunkRecords.join(parts[::-1]))
        for k in ("n", "mean", "m2", "m3", "m4", "lo", "hi"):
            assert getattr(joined.chunks, k).tobytes() == getattr(whole.chunks, k).tobytes(), (p.case.id, k)


class _Replay(executors._Distributed):
    """A pool in this process that delivers every result twice and loses each task's first
    attempt: the host must re-run the lost ones and count each (case, first chunk) once."""

    def __init__(self):
        self.case_timeout = None
        self.pending, self.seen = [], set()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def capacity(self):
        return 2

    def _dispatch(self, task):
        if len(self.pending) >= 2:
            return False
        self.pending.append(task)
        return True

    def _poll(self, timeout):
        out = []
        for t in self.pending:
            if t.key not in self.seen:
                self.seen.add(t.key)
                out.append(("lost", t, None))
            else:
                r = executors.execute(t)
                out += [("ok", t, r), ("ok", t, r)]
        self.pending = []
        return out[::-1]

    def _abandon(self, case_id):
        return 0


def test_lost_and_duplicated_batches_are_counted_once(case_file, in_process, small_batches):
    r = session.run([case_file], seed=7, executor=_Replay())
    assert numbers(r) == numbers(in_process)


def test_two_local_workers_give_the_in_process_numbers(case_file, in_process, small_batches):
    t0 = time.perf_counter()
    r = session.run([case_file], seed=7, executor=LocalPool(2))
    assert numbers(r) == numbers(in_process)
    assert r["harness"]["opencl"]["executor"] == "2 local worker processes"
    assert time.perf_counter() - t0 < 60


def test_a_worker_killed_mid_batch_has_its_batch_rerun(case_file, in_process, small_batches, monkeypatch, tmp_path):
    """SIGKILL one worker while it works on a batch (the test hook makes each batch of one case
    sleep first, so the kill lands mid-task): the batch runs again elsewhere, nothing twice."""
    monkeypatch.setenv(executors.SLEEP_ENV, "ex-walk-collision=0.7")
    monkeypatch.setenv(executors.PID_DIR_ENV, str(tmp_path))
    pool = LocalPool(2)
    out, killed = {}, []
    th = threading.Thread(target=lambda: out.setdefault("r", session.run([case_file], seed=7, executor=pool)))
    th.start()
    deadline = time.monotonic() + 60
    while not killed and time.monotonic() < deadline and th.is_alive():
        for f in os.listdir(tmp_path):
            pid = int(f)
            assert pid in pool.pids()
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
            break
        time.sleep(0.05)
    th.join(120)
    assert killed, "the hook never ran"
    assert pool.spawned == 3          # the killed worker was replaced
    assert numbers(out["r"]) == numbers(in_process)


HUNG = """
[[case]]
id = "hangs"
estimator = "kernel"
source = "REAL u = next_uniform(rng); for (;;) { } return u;"
mean = 0.5
trials = 262144

[[case]]
id = "fine"
estimator = "uniform"
integrand = "x"
trials = 262144
"""


def test_a_hung_kernel_times_out_its_case_and_the_run_goes_on(tmp_path, capsys):
    from harness.cli import main
    f = tmp_path / "hung.toml"
    f.write_text(HUNG)
    out = tmp_path / "r.json"
    t0 = time.perf_counter()
    code = main(["run", str(f), "--case-timeout", "4", "--json", str(out), "--html", str(tmp_path / "r.html"),
                 "--junit", str(tmp_path / "r.xml")])
    took = time.perf_counter() - t0
    assert code == 1
    r = json.loads(out.read_text())
    hung, fine = r["cases"]
    assert hung["verdict"] == "fail" and hung["reasons"][0].startswith("timed out after 4 s (0 of 1 batches done")
    assert "killed and replaced" in hung["reasons"][0]
    assert fine["verdict"] == "pass" and fine["trials"] == 262144
    assert r["harness"]["opencl"]["executor"] == "1 local worker process"
    assert "timed out after 4 s" in (tmp_path / "r.html").read_text()
    assert "timed out after 4 s" in (tmp_path / "r.xml").read_text()
    assert took < 40


def test_scheduler_without_dask_is_bad_input(monkeypatch, capsys, case_file):
    import sys
    from harness.cli import main
    monkeypatch.setitem(sys.modules, "distributed", None)
    assert main(["run", case_file, "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "pip install 'mc-harness[dask]'" in capsys.readouterr().err


def test_workers_and_scheduler_together_are_refused(capsys, case_file):
    from harness.cli import main
    assert main(["run", case_file, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2


def test_a_dask_cluster_gives_the_in_process_numbers(case_file, in_process, small_batches):
    distributed = pytest.importorskip("distributed", reason=DASK_OPTIONAL)
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        r = session.run([case_file], seed=7, executor=executors.DaskPool(cluster.scheduler_address))
    assert numbers(r) == numbers(in_process)
    assert r["harness"]["opencl"]["executor"].startswith("Dask scheduler")


TRANSPORT = "".join(f"""
[[case]]
id = "ex-sop-{m}"
estimator = "transport"
scene = "sphere-over-plane"
method = "{m.split('-')[0]}"
spp = 64
{'max_depth = 3' if m == 'bdpt' else ''}
""" for m in ("path", "path_nee", "light", "bdpt")) + "".join(f"""
[[case]]
id = "ex-spectral-sop-{m}"
estimator = "transport"
scene = "spectral-sphere-over-plane"
method = "{m}"
spp = 64
""" for m in ("light", "bdpt"))     # wavelengths drawn per sample: a split must not move them


@pytest.fixture
def small_units(monkeypatch):
    """Units of 2^16 paths (the host computes the units; workers render what they are given):
    three pixel ranges for path and path_nee, three batch ranges for light and bdpt, plus bdpt's
    strategy pictures."""
    from harness.transport import launch
    monkeypatch.setattr(launch, "PATHS_PER_UNIT", 1 << 16)


@pytest.fixture
def transport_file(tmp_path):
    f = tmp_path / "t.toml"
    f.write_text(TRANSPORT)
    return str(f)


@pytest.fixture
def transport_in_process(transport_file, device):
    return session.run([transport_file], seed=5, device=device)


def _same_render(a, b):
    drop = TIMES | {"paths_per_second", "trials_per_second", "efficiency"}
    strip = lambda r: [{k: v for k, v in c.items() if k not in drop} for c in r["cases"]]  # noqa: E731
    assert strip(a) == strip(b)


def test_renders_split_into_units_give_the_in_process_bytes(transport_file, transport_in_process, small_units):
    """Every method's render in pixel or batch ranges on two local workers: the same JSON as
    whole in this process (its image means, z maps and pictures included)."""
    from harness.pipeline import prepare
    from harness.transport.family import FAMILY
    units = {p.case.id: FAMILY.units(p, None, 0.01) for p in prepare([transport_file])}
    assert all(len(u) >= 3 for u in units.values()), units
    _same_render(transport_in_process, session.run([transport_file], seed=5, executor=LocalPool(2)))


def test_a_calibration_on_two_workers_gives_the_in_process_numbers(case_file, transport_file, device,
                                                                   small_batches, small_units):
    """Each seed's cases split across workers, integrals, walks and renders together: every rate,
    p-value and group row as in this process (only the time differs)."""
    from harness.calibrate import calibrate
    a = calibrate([case_file, transport_file], 2, device=device)
    b = calibrate([case_file, transport_file], 2, device=device, executor=LocalPool(2))
    assert a["checks"] and a["groups"] and a["transport_blocks"]["tests"] > 0
    assert {k: v for k, v in a.items() if k != "seconds"} == {k: v for k, v in b.items() if k != "seconds"}


def test_renders_split_on_a_dask_cluster_give_the_in_process_bytes(transport_file, transport_in_process,
                                                                   small_units):
    distributed = pytest.importorskip("distributed", reason=DASK_OPTIONAL)
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        r = session.run([transport_file], seed=5, executor=executors.DaskPool(cluster.scheduler_address))
    _same_render(transport_in_process, r)


def test_a_worker_killed_mid_render_has_its_range_rerun(transport_file, transport_in_process, small_units,
                                                       monkeypatch, tmp_path):
    """SIGKILL a worker while it renders a range of the light tracer's batches: the range runs
    again on the replacement, and the render is the in-process one."""
    monkeypatch.setenv(executors.SLEEP_ENV, "ex-sop-light=0.7")
    monkeypatch.setenv(executors.PID_DIR_ENV, str(tmp_path / "pids"))
    (tmp_path / "pids").mkdir()
    pool = LocalPool(2)
    out, killed = {}, []
    th = threading.Thread(target=lambda: out.setdefault("r", session.run([transport_file], seed=5, executor=pool)))
    th.start()
    deadline = time.monotonic() + 60
    while not killed and time.monotonic() < deadline and th.is_alive():
        for f in os.listdir(tmp_path / "pids"):
            os.kill(int(f), signal.SIGKILL)
            killed.append(int(f))
            break
        time.sleep(0.05)
    th.join(180)
    assert killed, "the hook never ran"
    assert pool.spawned == 3
    _same_render(transport_in_process, out["r"])


SAMPLER = """
[[case]]
id = "ex-cosine"
estimator = "sampler"
domain = "sphere"
samples = 50331648
source = '''
float3 sample(float2 u, float *density) {
  float r = sqrt(u.x), phi = 6.2831853f * u.y, z = sqrt(fmax(0.0f, 1.0f - u.x));
  *density = z / 3.14159265f;
  return (float3)(r * cos(phi), r * sin(phi), z);
}
float pdf(float3 w) { return w.z > 0.0f ? w.z / 3.14159265f : 0.0f; }
'''
"""


def test_sampler_units_in_workers_give_the_in_process_numbers(tmp_path, device):
    """A sampler case of three units of 2^24 samples, in two workers: the same JSON."""
    f = tmp_path / "s.toml"
    f.write_text(SAMPLER)
    a = session.run([str(f)], seed=5, device=device)
    b = session.run([str(f)], seed=5, device=device, executor=LocalPool(2))
    drop = TIMES | {"samples_per_second"}
    strip = lambda r: [{k: v for k, v in c.items() if k not in drop} for c in r["cases"]]  # noqa: E731
    assert strip(a) == strip(b) and a["cases"][0]["samples"] == 50331648


@pytest.mark.slow
def test_a_dask_case_that_hangs_times_out_and_its_worker_is_restarted(tmp_path, monkeypatch):
    """On Dask the hung worker is restarted by its nanny (the test hook sleeps forever, in the
    worker process, as a kernel that never returns would)."""
    distributed = pytest.importorskip("distributed", reason=DASK_OPTIONAL)
    monkeypatch.setenv(executors.SLEEP_ENV, "ex-hangs=-1")
    f = tmp_path / "d.toml"
    f.write_text("".join(f'[[case]]\nid = "{i}"\nestimator = "uniform"\nintegrand = "{g}"\ntrials = 262144\n\n'
                         for i, g in (("ex-before", "x"), ("ex-hangs", "x*x"), ("ex-after", "x*x*x"))))
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        r = session.run([str(f)], executor=executors.DaskPool(cluster.scheduler_address, 5))
    verdicts = {c["id"]: (c["verdict"], c["reasons"]) for c in r["cases"]}
    assert verdicts["ex-before"] == ("pass", []) and verdicts["ex-after"] == ("pass", [])
    assert verdicts["ex-hangs"][1][0].startswith("timed out after 5 s (0 of 1 batches done")


@pytest.mark.parametrize("method", ["path_nee", "light"])
def test_render_on_local_workers_writes_the_in_process_bytes(method, small_units, tmp_path, monkeypatch):
    """`render --workers 2` (how a user makes a long reference): the EXR's pixels and the JSON's
    means are those of the render in this process, in pixel ranges (path_nee) or batch ranges
    (light) of several units; the working directory is left clean."""
    import OpenImageIO as oiio
    from harness.cli import main
    monkeypatch.chdir(tmp_path)
    outs = {}
    for how, extra in (("here", []), ("workers", ["--workers", "2"])):
        assert main(["render", "sphere-over-plane", "--method", method, "--spp", "8", "--seed", "3",
                     "--exr", f"{how}.exr", "--json", f"{how}.json"] + extra) == 0
        exr = oiio.ImageInput.open(str(tmp_path / f"{how}.exr"))
        outs[how] = (exr.read_image("float"), json.loads((tmp_path / f"{how}.json").read_text()))
        exr.close()
    (a, ja), (b, jb) = outs["here"], outs["workers"]
    assert a.shape == (48, 48, 6) and np.array_equal(a, b)      # R, G, B and their variances
    assert ja["mean"] == jb["mean"] and ja["image_mean"] == jb["image_mean"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["here.exr", "here.json", "workers.exr", "workers.json"]
