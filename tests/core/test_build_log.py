"""What a build prints (harness/core/device.py): a warning in a user's own kernel source once,
in the compiler's words and pointing at the user's file; our own kernels' warnings never (kept
in the build-log cache); and never pyopencl's CompilerWarning or PoCL's tally on fd 2."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings

import pytest

from harness.core import device as dev
from harness.core.device import KernelSpec

# clang warns of `if ((a == b))` by default (-Wparentheses-equality)
WARNS = "__kernel void k(__global int *a) {\n  if ((a[0] == 1)) a[0] = 2;\n}\n"
SAMPLER = textwrap.dedent("""\
    /* uniform on the unit square */
    REAL2 sample(REAL2 u, REAL *density) {
      *density = 1.0f;
      if ((u.x == 2.0f)) u.x = 0.0f;
      return u;
    }

    REAL pdf(REAL2 x) { return 1.0f; }
    """)


def _spec(source: str) -> KernelSpec:
    # a define of its own, so that no other test's build of the same source is memoised
    return KernelSpec(source, (("LANES", "1"), ("MCH_TEST_BUILD_LOG", str(os.getpid()))), entry="k")


def test_our_kernels_warnings_are_kept_not_shown(device, capfd, tmp_path, monkeypatch):
    monkeypatch.setattr(dev, "BUILD_LOGS", tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                 # pyopencl's CompilerWarning would raise here
        device.build(_spec(WARNS + "// ours\n"), "built-in")
    out, err = capfd.readouterr()
    assert out == "" and err == "", err                # neither the warning nor "1 warning generated."
    logs = list(tmp_path.glob("*.log"))
    assert len(logs) == 1 and "extraneous parentheses" in logs[0].read_text()


def test_a_warning_in_the_users_file_is_shown_once(device, capfd, tmp_path, monkeypatch):
    monkeypatch.setattr(dev, "BUILD_LOGS", tmp_path / "logs")
    user = tmp_path / "mine.cl"
    user.write_text(WARNS)
    src = f'#line 1 "{user}"\n{WARNS}'
    device.build(_spec(src), "my case")
    device.build(KernelSpec(src, (("LANES", "1"), ("OTHER", "1")), entry="k"), "my case")   # a second build
    _, err = capfd.readouterr()
    lines = err.splitlines()
    assert lines == [f"mc-harness: {user}:2:13: warning: equality comparison with extraneous parentheses"], err


def test_our_suites_sources_are_ours():
    pkg = dev._PACKAGE
    src = f'#line 1 "{pkg / "suites" / "samplers" / "disk.cl"}"\nx\n#line 1 "/home/me/mine.cl"\ny\n#line 3 "c1.source"\n'
    assert dev.user_files(src) == {"/home/me/mine.cl", "c1.source"}


def _harness(*args, cache, cwd):
    env = {**{k: v for k, v in os.environ.items() if k not in ("CI", "POCL_CACHE_DIR")},
           "MC_HARNESS_CACHE": str(cache)}
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True, env=env, cwd=cwd)


def test_a_users_sampler_warning_through_the_cli_and_a_cold_builtin_build_is_silent(tmp_path):
    (tmp_path / "square.cl").write_text(SAMPLER)
    (tmp_path / "case.toml").write_text('[[case]]\nid = "square-warn"\nestimator = "sampler"\ndomain = "square"\n'
                                        'source_file = "square.cl"\nsamples = 65536\n')
    p = _harness("run", str(tmp_path / "case.toml"), cache=tmp_path / "cache", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stderr.splitlines() == [f"mc-harness: {tmp_path / 'square.cl'}:4:12: warning: equality comparison "
                                     "with extraneous parentheses"], p.stderr
    # a built-in scene's first build, in a cache of its own: nothing on stderr
    p = _harness("render", "furnace", "--spp", "1", cache=tmp_path / "cold", cwd=tmp_path)
    assert p.returncode == 0 and p.stderr == "", p.stderr
