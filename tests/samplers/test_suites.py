"""The built-in suites `samplers` and `samplers-broken`: every case well formed (its source there,
each twin's knob in its source, every source used), every correct sampler passing at the suite's
own sample counts and every twin caught by the check it names (slow: the whole suites, 2^24
samples a case where the case does not ask for more), and a quick pass of each at 2^20 samples on the checks that need no power."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from harness.case_files import builtin_suites, resolve
from harness.core.verdicts import decide
from harness.pipeline import examine_case, prepare

SOURCES = Path(builtin_suites()["samplers"]).parent / "samplers"
SEED = 20261214


def _cases(suite: str):
    return list(resolve(suite).cases)


def test_every_case_is_a_sampler_with_its_source():
    for suite in ("samplers", "samplers-broken"):
        cases = _cases(suite)
        assert cases and all(c.estimator == "sampler" for c in cases), suite
        assert len({c.id for c in cases}) == len(cases), suite


def test_every_twin_names_what_catches_it_and_sets_a_knob_of_its_source():
    good = {c.source_name: c for c in _cases("samplers")}
    for c in _cases("samplers-broken"):
        assert c.expect == "fail" and c.fails, c.id
        # the knob: a define the source tests (#if, #ifdef, #ifndef, defined()), or one of microfacet.h's
        knobs = [k for k, _ in c.defines
                 if re.search(rf"#\s*if(?:n?def)?\b[^\n]*\b{k}\b|defined\({k}\)", c.source) or k.startswith("MICROFACET_")]
        assert knobs, f"{c.id}: none of its defines {dict(c.defines)} is a twin knob of {c.source_name}"
        assert c.source_name in good, f"{c.id}: its source {c.source_name} has no correct case in samplers"


def test_every_source_is_used():
    used = {Path(c.source_name).name for s in ("samplers", "samplers-broken") for c in _cases(s)}
    assert {p.name for p in SOURCES.glob("*.cl")} == used


TEST_SAMPLES = 1 << 24      # the suites' cases at the default 10⁸ take half an hour on two cores


def _run(device, suite: str, samples: int | None = None):
    """the suite's verdicts under the run's Holm; samples, when given, for every case, else
    TEST_SAMPLES for the cases that leave theirs at the default (a twin that needs more says so)"""
    from harness.samplers.cases import DEFAULT_SAMPLES
    return decide([examine_case(device, p, SEED, samples or (TEST_SAMPLES if p.case.samples == DEFAULT_SAMPLES
                                                             else p.case.samples), 0.01)
                   for p in prepare([suite])], 0.01)


QUICK = 1 << 20
QUICK_CHECKS = ("domain", "density", "weight", "albedo")   # no power needed: any sample, any count


@pytest.mark.slow
def test_the_suite_is_sound_at_a_million_samples(device):
    """Every correct sampler's samples in its domain, finite, with the pdf's density and (with
    eval) weight · density = eval: the checks that 2^20 samples decide as well as 10⁸."""
    for v in _run(device, "samplers", QUICK):
        bad = [f"{c.name}: {c.reason}" for c in v.checks if c.name in QUICK_CHECKS and c.outcome == "fail"]
        assert not bad, (v.run.case.id, bad)


@pytest.mark.slow
def test_run_samplers_passes(device):
    failed = {v.run.case.id: v.failed_reasons for v in _run(device, "samplers") if v.verdict != "pass"}
    assert not failed, failed


@pytest.mark.slow
def test_run_samplers_broken_catches_every_twin_by_its_check(device):
    missed = {v.run.case.id: v.failed_reasons for v in _run(device, "samplers-broken") if not v.caught}
    assert not missed, missed
