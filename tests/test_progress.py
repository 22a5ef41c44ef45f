"""The progress bar (harness/progress.py): a tqdm bar on stderr when it is a terminal, nothing
anywhere else (pipes, CI, `run --json -`)."""
from __future__ import annotations

import fcntl
import json
import os
import pty
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest

from harness import progress, session
from harness.executors import LocalPool

TWO_CASES = '''
[[case]]
id = "uniform-smooth"
estimator = "uniform"
integrand = "exp(-x)*sin(3*x) + x**2"

[[case]]
id = "uniform-peaked"
estimator = "uniform"
integrand = "1/(1 + 100*(x - 0.3)**2)"
'''


def _env(**extra) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    return {**env, **extra}


def _with_tty_stderr(args: list[str], env: dict[str, str], cols: int = 120) -> tuple[str, str, int]:
    """`python -m harness ARGS` with stderr on a pseudo-terminal (stdout a pipe): (stdout, the
    terminal's bytes as text, exit code)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, cols, 0, 0))
    p = subprocess.Popen([sys.executable, "-m", "harness", *args], stdout=subprocess.PIPE, stderr=slave,
                         stdin=subprocess.DEVNULL, env=env)
    os.close(slave)
    seen = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:           # EIO: the child closed its end
            break
        if not chunk:
            break
        seen += chunk
    out = p.stdout.read().decode()
    code = p.wait()
    os.close(master)
    return out, seen.decode(errors="replace"), code


def test_wanted_only_on_a_terminal_outside_ci(monkeypatch):
    class Tty:
        def isatty(self):
            return True
    monkeypatch.delenv("CI", raising=False)
    assert progress.wanted(stream=Tty())
    assert not progress.wanted(stream=open(os.devnull, "w"))
    assert not progress.wanted(Path("-"), stream=Tty())
    monkeypatch.setenv("CI", "true")
    assert not progress.wanted(stream=Tty())
    assert not progress.bar("run", "case")          # the silent stand-in: falsy, so no callback is made


def test_render_on_a_terminal_shows_a_bar_of_paths():
    # 4096 spp × 32 × 32 pixels: 8 launches, so tqdm redraws (at most every 0.1 s) between them
    out, err, code = _with_tty_stderr(["render", "furnace", "--spp", "4096"], _env())
    assert code == 0, err
    frames = [f for f in err.split("\r") if f.startswith("render:")]
    assert len(frames) >= 2, err
    assert all("/4.19M paths" in f and "%|" in f for f in frames), frames
    assert "path/s" in frames[-1] and not frames[-1].startswith("render:   0%"), frames
    assert out.startswith("furnace: 32x32 at 4096 spp")


def test_a_terminal_without_a_size_still_gets_a_bar():
    out, err, code = _with_tty_stderr(["render", "furnace", "--spp", "16"], _env(), cols=0)
    assert code == 0 and "render:" in err and "paths" in err, err


def test_run_on_a_terminal_counts_cases(tmp_path):
    (tmp_path / "two.toml").write_text(TWO_CASES)
    out, err, code = _with_tty_stderr(["run", str(tmp_path / "two.toml"), "--trials", "100000"], _env())
    assert code == 0, err
    assert "/2 cases" in err and "run:" in err, err
    assert "2 passed" in out


def test_no_bar_in_ci_or_without_a_terminal_or_with_json_on_stdout(tmp_path):
    _, err, code = _with_tty_stderr(["render", "furnace", "--spp", "16"], _env(CI="true"))
    assert code == 0 and err == "", err
    p = subprocess.run([sys.executable, "-m", "harness", "render", "furnace", "--spp", "16"],
                       capture_output=True, text=True, env=_env())
    assert p.returncode == 0 and p.stderr == "", p.stderr
    (tmp_path / "two.toml").write_text(TWO_CASES)
    out, err, code = _with_tty_stderr(["run", str(tmp_path / "two.toml"), "--trials", "100000", "--json", "-"],
                                      _env())
    assert code == 0
    assert "cases [" not in err and "%|" not in err, err
    assert "2 passed" in err                       # the summary moves to stderr; stdout is the JSON alone
    assert json.loads(out)["summary"]["failed"] == 0
    assert not (Path.cwd() / "-").exists()


def _monotone_to(calls, total):
    dones = [d for d, _, _ in calls]
    assert all(t == total for _, t, _ in calls), calls
    assert dones == sorted(dones) and dones[-1] == total and 0 <= dones[0], calls


def test_run_reports_cases_done_fractional_within_a_case(tmp_path, device):
    (tmp_path / "two.toml").write_text(TWO_CASES)
    calls = []
    # 2^26 trials: several launches of 2^25 draws per case, each reporting its fraction
    session.run([str(tmp_path / "two.toml")], trials=1 << 26, device=device,
                progress=lambda d, t, label: calls.append((d, t, label)))
    _monotone_to(calls, 2)
    assert any(0 < d < 1 for d, _, _ in calls) and any(1 < d < 2 for d, _, _ in calls), calls
    assert {label for _, _, label in calls} == {"uniform-smooth", "uniform-peaked"}


def test_workers_report_cases_and_their_batches(tmp_path):
    (tmp_path / "two.toml").write_text(TWO_CASES)
    calls = []
    session.run([str(tmp_path / "two.toml")], trials=1 << 24, executor=LocalPool(2),
                progress=lambda d, t, label: calls.append((d, t, label)))
    _monotone_to(calls, 2)


def test_calibrate_on_a_terminal_counts_seeds_by_cases(tmp_path):
    (tmp_path / "two.toml").write_text(TWO_CASES)
    out, err, code = _with_tty_stderr(["calibrate", str(tmp_path / "two.toml"), "--seeds", "3", "--trials", str(1 << 26)],
                                      _env())
    assert code in (0, 1), err
    frames = [f for f in err.split("\r") if f.startswith("calibrate:")]
    assert frames and all("/6 [" in f for f in frames), err           # 3 seeds × 2 cases
    assert "seed 2/3" in err or "seed 3/3" in err, err
