"""The sampler family on the device: a correct sampler passes every check, each kind of broken
one is caught by the check named for it, runs are reproducible however they are cut into
units, and bad input gets one line and its exit code."""
import json

import numpy as np
import pytest

from harness.core.verdicts import decide
from harness.pipeline import examine_case, examine_units, prepare
from harness.families import family_of
from tests.helpers import cli

N = 1 << 22     # samples per case here: enough for the twins below, a few seconds each

COSINE = """
float3 sample(float2 u, float *density) {
  float r = sqrt(u.x), phi = 6.2831853f * u.y, z = sqrt(fmax(0.0f, 1.0f - u.x));
  *density = z / 3.14159265f;
  return (float3)(r * cos(phi), r * sin(phi), z);
}
float pdf(float3 w) { return w.z > 0.0f ? w.z / 3.14159265f : 0.0f; }
"""

# a BSDF-like cosine lobe with albedo RHO: eval = RHO cos θ / π, weight RHO
LOBE = COSINE + """
float eval(float3 w) { return w.z > 0.0f ? RHO * w.z / 3.14159265f : 0.0f; }
"""


def _case_file(tmp_path, cases: list[dict]) -> str:
    lines = []
    for c in cases:
        lines.append("[[case]]")
        for k, v in c.items():
            if isinstance(v, str) and "\n" in v:
                lines.append(f'{k} = """{v}"""')
            elif isinstance(v, dict):
                lines.append(f"{k} = {{ " + ", ".join(f"{a} = {json.dumps(b)}" for a, b in v.items()) + " }")
            else:
                lines.append(f"{k} = {json.dumps(v)}")
    p = tmp_path / "cases.toml"
    p.write_text("\n".join(lines) + "\n")
    return str(p)


def _run(device, tmp_path, cases, seed=7):
    prepared = prepare([_case_file(tmp_path, cases)])
    return {v.run.case.id: v for v in decide([examine_case(device, p, seed, None, 0.01) for p in prepared], 0.01)}


def _lobe(src, rho="0.8f", **kw):
    sample = src.replace("float3 sample(float2 u, float *density) {", "float3 sample(float2 u, float *density, float *weight) {")
    return {"estimator": "sampler", "domain": "sphere", "samples": N, "source": sample, "defines": {"RHO": rho}, **kw}


def test_a_correct_sampler_passes_every_check(device, tmp_path):
    lobe = _lobe(LOBE.replace("*density = z / 3.14159265f;", "*density = z / 3.14159265f; *weight = RHO;"), id="lobe")
    vs = _run(device, tmp_path, [{"id": "cosine", "estimator": "sampler", "domain": "sphere", "samples": N,
                                  "source": COSINE}, lobe])
    for v in vs.values():
        assert v.verdict == "pass", v.failed_reasons
        names = {c.name for c in v.checks}
        assert {"domain", "density", "pdf_integral", "mean"} <= names and sum(n.startswith("chi2") for n in names) == 3
    assert {"weight", "weight_mean", "albedo"} <= {c.name for c in vs["lobe"].checks}
    t = vs["cosine"].run.truth
    assert abs(t.pdf_integral - 1) < 1e-6
    # the lobe's albedo by quadrature, against its closed form
    assert vs["lobe"].run.truth.eval_integral == pytest.approx(0.8, rel=1e-6)
    j = family_of(vs["cosine"].run.case).json(vs["cosine"], 0.01, 20)
    assert j["family"] == "samplers" and j["verdict"] == "pass" and len(j["map"]["observed"]) == 32
    assert sum(map(sum, j["map"]["observed"])) == N
    # 4M samples find a few % over a tenth of the mass (THEORY §13: ε ≈ √(λ/(N m)))
    assert 0.005 < j["detectable_density_error"] < 0.05


TWINS = [
    # a density that disagrees with pdf (the sampler forgot the 1/π)
    ("density", COSINE.replace("*density = z / 3.14159265f;", "*density = z;"), "density"),
    # samples that are not finite for small u.x
    ("nan", COSINE.replace("float r = sqrt(u.x)", "float r = u.x < 1e-3f ? NAN : sqrt(u.x)"), "domain"),
    # the pdf of a lobe integrating to 1.02
    ("unnormalised", COSINE.replace("w.z / 3.14159265f : 0.0f; }", "1.02f * w.z / 3.14159265f : 0.0f; }")
     .replace("*density = z / 3.14159265f;", "*density = 1.02f * z / 3.14159265f;"), "pdf_integral"),
    # a sampler that fails 1 % of the time where its pdf says it never does
    ("fails", COSINE.replace("*density = z / 3.14159265f;", "*density = u.y < 0.01f ? 0.0f : z / 3.14159265f;"),
     "pdf_integral"),
    # a missing Jacobian: r = u instead of √u, density still claimed cosine
    ("jacobian", COSINE.replace("float r = sqrt(u.x)", "float r = u.x").replace(
        "z = sqrt(fmax(0.0f, 1.0f - u.x))", "z = sqrt(fmax(0.0f, 1.0f - u.x * u.x))"), "chi2"),
]


@pytest.mark.parametrize("name, src, check", TWINS, ids=[t[0] for t in TWINS])
def test_each_broken_sampler_is_caught_by_its_check(device, tmp_path, name, src, check):
    v = _run(device, tmp_path, [{"id": name, "estimator": "sampler", "domain": "sphere", "samples": N,
                                 "source": src, "expect": "fail", "fails": [check]}])[name]
    assert v.verdict == "pass", v.failed_reasons          # expected to fail, and caught
    assert any(c.name.startswith(check) and c.outcome == "fail" for c in v.checks)
    if name == "nan":
        u = v.run.u_at["first_bad"]
        assert u[0] < 1e-3                                 # the u quoted reproduces the failure
        assert "u = (" in next(c.reason for c in v.checks if c.name == "domain")


@pytest.mark.parametrize("name, src, check", [
    ("weight", LOBE.replace("*density = z / 3.14159265f;", "*density = z / 3.14159265f; *weight = RHO * 1.01f;"), "weight"),
    ("albedo", LOBE.replace("*density = z / 3.14159265f;", "*density = z / 3.14159265f; *weight = RHO;"), "albedo"),
])
def test_broken_weights_are_caught(device, tmp_path, name, src, check):
    rho = "1.05f" if name == "albedo" else "0.8f"
    v = _run(device, tmp_path, [_lobe(src, rho, id=name, expect="fail", fails=[check])])[name]
    assert v.verdict == "pass", v.failed_reasons
    failed = [c.name for c in v.checks if c.outcome == "fail"]
    assert check in failed and not any(n.startswith(("chi2", "density", "domain")) for n in failed), failed


def test_a_lobe_never_sampled_is_seen_by_the_weights_mean_alone(device, tmp_path):
    """eval has a second lobe (the lower hemisphere, say a forgotten transmission) that sample
    never draws, and pdf rightly says so: samples, densities and weights agree everywhere they
    are drawn, and only E[w] against ∫eval sees the light that is lost."""
    src = LOBE.replace("*density = z / 3.14159265f;", "*density = z / 3.14159265f; *weight = RHO;") \
        .replace("RHO * w.z / 3.14159265f : 0.0f; }", "RHO * w.z / 3.14159265f : -0.05f * w.z / 3.14159265f; }")
    v = _run(device, tmp_path, [_lobe(src, id="lost", expect="fail", fails=["weight_mean"])])["lost"]
    assert v.verdict == "pass", v.failed_reasons
    assert [c.name for c in v.checks if c.outcome == "fail"] == ["weight_mean"]


def test_same_seed_same_counts_whatever_the_units(device, tmp_path):
    p = prepare([_case_file(tmp_path, [{"id": "cosine", "estimator": "sampler", "domain": "sphere", "samples": N,
                                       "source": COSINE}])])[0]
    fam = family_of(p.case)
    whole = fam.run_unit(device, p, (0, N), 3)
    parts = [fam.run_unit(device, p, (f, N // 4), 3) for f in range(0, N, N // 4)]
    joined = fam.join(p, parts)
    assert np.array_equal(joined.cells, whole.cells) and joined.stats == whole.stats
    assert np.allclose(joined.sums, whole.sums, rtol=1e-12)     # sums: the same up to their order
    assert not np.array_equal(fam.run_unit(device, p, (0, N), 4).cells, whole.cells)
    v = examine_units(p, parts)
    assert v.run.samples == N


def test_calibration_of_a_correct_sampler(device, tmp_path):
    """20 seeds of a correct sampler at 2^20 samples: every check's raw p-values look uniform
    (KS at α = 0.001) and the χ² rejects at α = 0.05 in at most 5 of 20 (binomial, p ≈ 0.016)."""
    from scipy import stats
    prepared = prepare([_case_file(tmp_path, [{"id": "cosine", "estimator": "sampler", "domain": "sphere",
                                              "samples": 1 << 20, "source": COSINE}])])
    ps = {}
    for seed in range(1, 21):
        v = examine_case(device, prepared[0], seed, None, 0.01)
        for c in family_of(v.run.case).null_checks(v):
            ps.setdefault(c.name, []).append(c.p_value)
    for name, p in ps.items():
        if name.startswith("chi2"):
            assert stats.kstest(p, "uniform").pvalue > 1e-3, (name, p)
            assert sum(x < 0.05 for x in p) <= 5


def test_bad_input_gets_one_line_and_its_exit_code(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[case]]\nid = "x"\nestimator = "sampler"\ndomain = "sphere"\nsource = "float3 sample(float2 u, float *d) { return (float3)(0); }"\n')
    r = cli("run", str(bad))
    assert r.returncode == 2 and "defines no function 'pdf'" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    bad.write_text('[[case]]\nid = "x"\nestimator = "sampler"\ndomain = "disk"\nsource = "x"\n')
    r = cli("run", str(bad))
    assert r.returncode == 2 and "unknown domain 'disk'" in r.stderr
    bad.write_text('[[case]]\nid = "x"\nestimator = "sampler"\ndomain = "sphere"\nsource_file = "nope.cl"\n')
    r = cli("run", str(bad))
    assert r.returncode == 2 and "nope.cl" in r.stderr and "field 'source_file'" in r.stderr
    bad.write_text('[[case]]\nid = "x"\nestimator = "sampler"\ndomain = "sphere"\nsamples = 65536\nsource = """\n'
                   'float3 sample(float2 u, float *density) { return oops; }\nfloat pdf(float3 w) { return 1.0f; }\n"""\n')
    r = cli("run", str(bad))
    assert r.returncode == 3 and "x.source:1" in r.stderr and "oops" in r.stderr


def test_the_kernels_azimuth_is_atan2_to_float_rounding(device):
    """samplers.cl's own float atan2 (cells' φ): within 3·10⁻⁷ rad of float64's atan2 over
    random directions, the axes and tiny vectors; a cell boundary moves no further."""
    import pyopencl as cl
    from harness.core.device import KERNEL_DIR
    text = (KERNEL_DIR / "samplers.cl").read_text()
    fn = text[text.index("#if REAL_IS_DOUBLE\n#define azimuth"):text.index("/* a = (1 - z)/2 without")]
    src = '#include "rng.h"\n' + fn + ("__kernel void k(__global const float2 *p, __global float *o) "
                                       "{ size_t j = get_global_id(0); o[j] = azimuth(p[j].y, p[j].x); }")
    prg = cl.Program(device.context, src).build(options=[f"-I{KERNEL_DIR}", "-DLANES=1", "-DREAL_IS_DOUBLE=0"])
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(1 << 20, 2)).astype(np.float32)
    pts[:100] = [1, 0]
    pts[100:200, 1] = 0
    pts[200:300, 0] = 0
    pts[300:400] *= np.float32(1e-30)
    pb = cl.Buffer(device.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=pts)
    ob = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, size=pts.shape[0] * 4)
    cl.Kernel(prg, "k")(device.queue, (pts.shape[0],), None, pb, ob)
    out = np.empty(pts.shape[0], np.float32)
    cl.enqueue_copy(device.queue, out, ob)
    ref = np.arctan2(pts[:, 1].astype(np.float64), pts[:, 0].astype(np.float64))
    assert np.abs(out - ref).max() < 3e-7


def test_a_case_no_grid_can_test_fails_by_its_quadrature_check(device, tmp_path):
    """A pdf that is NaN where the sampler never goes (z < −0.5): no cell mass can be integrated,
    no χ² made, and the case fails by `quadrature` rather than passing on its other checks."""
    src = COSINE.replace("float pdf(float3 w) { return", "float pdf(float3 w) { return w.z < -0.5f ? NAN :")
    v = _run(device, tmp_path, [{"id": "nan-pdf", "estimator": "sampler", "domain": "sphere", "samples": N,
                                 "source": src, "expect": "fail", "fails": ["quadrature"]}])["nan-pdf"]
    assert v.verdict == "pass", v.failed_reasons
    assert all(c.outcome == "not_applicable" for c in v.checks if c.name.startswith("chi2"))
    assert next(c for c in v.checks if c.name == "quadrature").outcome == "fail"
