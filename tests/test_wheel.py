"""The package as a user installs it: a wheel built from this checkout, installed into a fresh
virtual environment in a temporary folder, runs a built-in suite, `check-samples` and a user's
pytest file (through the plugin's entry point) from a folder of their own, with the kernels found
through the package alone.

The fresh environment gets the test environment's dependencies (numpy, pyopencl, ...) without
its copy of this project: every entry of this environment's site-packages except the project's
own (its dist-info, editable finder and .pth) is linked into one folder that a .pth file puts on
the new environment's path. (A .pth naming this site-packages itself would not run its editable
finder, since Python reads .pth files only in site directories, but its dist-info would still
be a second mc-harness with the plugin's entry point.) PyPI is never asked."""
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
NOT_SOURCE = {".git", ".venv", "results", "build", "dist"}     # at the top of the checkout
OWN_PACKAGES = ("harness", "reports")
OWN_PREFIXES = ("mc_harness", "__editable__")     # its dist-info, its editable finder and .pth

USER_CASES = '''
[[case]]
id = "user-importance"
estimator = "importance"
integrand = "x**2"
pdf = "2*x"
sample = "sqrt(u)"
trials = 262144

[[case]]
id = "user-walk"
estimator = "walk"
source = "1"
kernel = "0.5"
at = 0.3
method = "roulette"
survival = 0.7
trials = 65536

[[case]]
id = "user-furnace"
estimator = "transport"
scene = "furnace"
method = "path"
spp = 16
'''

USER_TESTS = '''
import numpy as np
import harness.ci.pytest_plugin
from harness.ci.pytest_plugin import assert_unbiased, check_kernel

def test_the_installed_plugin():
    assert harness.ci.pytest_plugin.__file__.startswith({venv!r}), harness.ci.pytest_plugin.__file__

def test_values():
    assert_unbiased(np.random.default_rng(1).random(1 << 16), mean=0.5)

def test_kernel():
    check_kernel("REAL u = next_uniform(rng); return u * u;", mean=1 / 3, variance=4 / 45, trials=1 << 18)

def test_biased_kernel_fails():
    check_kernel("REAL u = next_uniform(rng); return u * u * 1.05f;", mean=1 / 3, trials=1 << 20)

def test_case_file(mc_harness):          # the fixture: the plugin registered by its entry point
    r = mc_harness.run_suite("cases.toml")   # an integral, a walk and a render (kernels/transport/)
    assert r["summary"]["passed"] == 3, r["summary"]
'''

# Run inside the fresh environment: where everything it imports comes from.
WHERE = '''
import importlib.metadata, json, sys
import harness, harness.kernels, harness.ci.pytest_plugin
from harness.core.device import KERNEL_DIR
print(json.dumps({"harness": harness.__file__, "kernels": str(KERNEL_DIR), "path": sys.path,
                  "meta_path": [repr(f) for f in sys.meta_path],
                  "dists": [str(d.locate_file("")) for d in importlib.metadata.distributions() if d.name == "mc-harness"],
                  "pytest11": [e.value for e in importlib.metadata.entry_points(group="pytest11")]}))
'''


def _copy_source(dst: Path) -> None:
    """The checkout as a clone has it (working-tree edits included), so the build's own folders
    (build/, *.egg-info) land in the copy, not in the shared checkout."""
    def ignore(folder, names):
        skip = {n for n in names if n in ("__pycache__", ".pytest_cache") or n.endswith(".egg-info")}
        return skip | (NOT_SOURCE & set(names) if Path(folder) == ROOT else set())
    shutil.copytree(ROOT, dst, ignore=ignore, symlinks=True)


def _run(cmd, cwd, env) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)


def _clean_env(venv_dir: Path) -> dict[str, str]:
    """The user's shell: the fresh environment first on PATH, nothing that points Python or
    pytest at this checkout or at the outer test session."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PYTHON", "PYTEST", "VIRTUAL_ENV", "MC_HARNESS_TEST"))}
    env["PATH"] = f"{venv_dir / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["VIRTUAL_ENV"] = str(venv_dir)
    env["PYTHONNOUSERSITE"] = "1"
    # a cache of its own: the fresh -I path makes every build new, and they would pile up in the user's
    env["MC_HARNESS_CACHE"] = str(venv_dir.parent / "cache")
    return env


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    base = tmp_path_factory.mktemp("wheel")
    assert ROOT not in base.parents and base != ROOT
    src, dist, venv_dir, deps, user = (base / n for n in ("src", "dist", "venv", "deps", "user"))
    _copy_source(src)
    p = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(src)],
             base, dict(os.environ))
    assert p.returncode == 0, ("pip wheel failed (it needs setuptools >= 70.1 here: pip install -e '.[test]'):\n"
                               + p.stdout + p.stderr)
    (wheel,) = dist.glob("mc_harness-*.whl")

    venv.EnvBuilder(with_pip=False, symlinks=True).create(venv_dir)
    here = Path(sysconfig.get_paths()["purelib"])
    deps.mkdir()
    for entry in here.iterdir():
        if entry.name not in OWN_PACKAGES and not entry.name.startswith(OWN_PREFIXES) and entry.suffix != ".pth":
            (deps / entry.name).symlink_to(entry)
    env = _clean_env(venv_dir)
    py = str(venv_dir / "bin" / "python")
    purelib = _run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], base, env).stdout.strip()
    Path(purelib, "test-dependencies.pth").write_text(f"{deps}\n")
    # pip itself comes from the linked folder; it installs into the fresh environment's prefix
    p = _run([py, "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)], base, env)
    assert p.returncode == 0, p.stdout + p.stderr
    user.mkdir()
    return {"wheel": wheel, "venv": venv_dir, "user": user, "env": env, "py": py, "src": src}


def test_wheel_holds_every_source_file(installed):
    """Every module, suite, scene, template and kernel of the checkout is in the wheel, kernels/
    as harness/kernels/ (a file type the package data globs miss fails here)."""
    src = installed["src"]
    with zipfile.ZipFile(installed["wheel"]) as z:
        names = set(z.namelist())
    wanted = set()
    for top, into in (("harness", "harness"), ("reports", "reports"), ("kernels", "harness/kernels")):
        for f in (src / top).rglob("*"):
            if f.is_file() and "__pycache__" not in f.parts:
                wanted.add(f"{into}/{f.relative_to(src / top).as_posix()}")
    assert any(n.startswith("harness/kernels/") and n.endswith(".h") for n in wanted)
    missing = sorted(wanted - names)
    assert not missing, f"{len(missing)} files of the checkout are not in the wheel: {missing[:20]}"


def test_the_fresh_environment_does_not_see_the_checkout(installed):
    p = _run([installed["py"], "-c", WHERE], installed["user"], installed["env"])
    assert p.returncode == 0, p.stderr
    w = json.loads(p.stdout)
    venv_dir = str(installed["venv"])
    assert w["harness"].startswith(venv_dir) and w["kernels"].startswith(venv_dir), w
    assert Path(w["kernels"], "rng.h").is_file()
    assert not [s for s in w["path"] if s.startswith(str(ROOT))], w["path"]
    assert not [f for f in w["meta_path"] if "editable" in f.lower()], w["meta_path"]
    assert len(w["dists"]) == 1 and w["dists"][0].startswith(venv_dir), w["dists"]
    assert w["pytest11"].count("harness.ci.pytest_plugin") == 1, w["pytest11"]


def test_a_suite_and_check_samples_from_another_folder(installed):
    user, env = installed["user"], installed["env"]
    exe = str(installed["venv"] / "bin" / "mc-harness")
    p = _run([exe, "run", "integrals", "--trials", "65536", "--json", "r.json"], user, env)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    r = json.loads((user / "r.json").read_text())
    assert r["summary"]["failed"] == 0 and r["summary"]["passed"] == len(r["cases"]) > 10, r["summary"]
    np.save(user / "values.npy", np.random.default_rng(3).exponential(2.0, 1 << 16))
    # the report's templates come from the package too (rendered here: a run's report takes 14 s more)
    p = _run([exe, "check-samples", "values.npy", "--mean", "2", "--json", "s.json", "--html", "s.html"], user, env)
    assert p.returncode == 0, p.stdout + p.stderr
    assert json.loads((user / "s.json").read_text())["cases"][0]["verdict"] == "pass"
    assert "<table" in (user / "s.html").read_text()


def test_a_users_pytest_file(installed):
    """The plugin by its entry point alone (no -p), in a project of the user's: 4 pass and the
    planted 5 % bias fails, with the harness's message."""
    user, env = installed["user"], installed["env"]
    (user / "cases.toml").write_text(USER_CASES)
    (user / "test_user.py").write_text(USER_TESTS.format(venv=str(installed["venv"])))
    p = _run([installed["py"], "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_user.py"], user, env)
    out = p.stdout + p.stderr
    assert p.returncode == 1 and "1 failed, 4 passed" in out, out[-4000:]
    assert "failed at α = 0.01" in out and "bias: mean" in out, out[-4000:]


def test_a_zipped_install_copies_its_kernels_out(installed):
    """harness imported from the wheel file itself: its kernels are no folder there, and -I
    needs one, so they are copied out, every file."""
    wheel = str(installed["wheel"])
    code = ("import harness, json; from harness.core.device import KERNEL_DIR as k; print(json.dumps("
            "[harness.__file__, str(k), sorted(p.relative_to(k).as_posix() for p in k.rglob('*') if p.is_file())]))")
    p = _run([installed["py"], "-c", code], installed["user"], {**installed["env"], "PYTHONPATH": wheel})
    assert p.returncode == 0, p.stderr
    where, kernels, files = json.loads(p.stdout)
    assert where.startswith(wheel) and not kernels.startswith((wheel, str(installed["venv"])))
    with zipfile.ZipFile(wheel) as z:
        shipped = sorted(n.removeprefix("harness/kernels/") for n in z.namelist()
                         if n.startswith("harness/kernels/") and not n.endswith("/"))
    assert files == shipped and "rng.h" in files
