"""Mitsuba 3's χ² test (mitsuba.chi2.ChiSquareTest at its defaults: 10⁶ samples, 101 rows,
4 quadrature steps per cell, α = 0.01) against the harness's sampler family on the samplers
issue 21 names: a correct uniform cone of half-angle 0.3 rad, and a 4xy square sampler whose
samples are shifted by 1/4096. Needs the optional extra (pip install mitsuba); run from the
checkout: `.venv/bin/python docs/measure_chi2.py`. docs/results.md quotes its output."""
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import mitsuba as mi

mi.set_variant("llvm_ad_rgb")
import drjit as dr  # noqa: E402
from mitsuba.chi2 import ChiSquareTest, PlanarDomain, SphericalDomain  # noqa: E402

HALF, SHIFT = 0.3, 1.0 / 4096


def cone_sample(u):
    c = math.cos(HALF)
    z = 1 - u.x * (1 - c)
    r = dr.safe_sqrt(1 - z * z)
    phi = 2 * math.pi * u.y
    return mi.Vector3f(r * dr.cos(phi), r * dr.sin(phi), z)


def cone_pdf(w):
    c = math.cos(HALF)
    return dr.select(w.z >= c, 1 / (2 * math.pi * (1 - c)), 0.0)


def square_sample(u):
    x, y = dr.sqrt(u.x), dr.sqrt(u.y)
    return mi.Vector2f(SHIFT + x * (1 - SHIFT), SHIFT + y * (1 - SHIFT))


def square_pdf(p):
    return 4 * p.x * p.y


def mitsuba(name, domain, sample, pdf):
    t = ChiSquareTest(domain=domain, sample_func=sample, pdf_func=pdf, sample_dim=2)
    ok = t.run()
    return {"case": name, "rejects": not ok, "p_value": float(t.p_value), "messages": t.messages.strip().splitlines()[-3:]}


OURS = """
[[case]]
id = "cone"
estimator = "sampler"
domain = "sphere"
samples = {n}
source = '''
float3 sample(float2 u, float *density) {{
  float c = cos(0.3f), z = 1.0f - u.x * (1.0f - c), r = sqrt(fmax(0.0f, 1.0f - z * z)), phi = 6.2831853f * u.y;
  *density = 1.0f / (6.2831853f * (1.0f - c));
  return (float3)(r * cos(phi), r * sin(phi), z);
}}
float pdf(float3 w) {{ float c = cos(0.3f); return w.z >= c ? 1.0f / (6.2831853f * (1.0f - c)) : 0.0f; }}
'''

[[case]]
id = "square-shifted"
estimator = "sampler"
domain = "square"
samples = {n}
source = '''
float2 sample(float2 u, float *density) {{
  float2 x = (float2)(1.0f / 4096) + sqrt(u) * (1.0f - 1.0f / 4096);
  *density = 4.0f * x.x * x.y;
  return x;
}}
float pdf(float2 x) {{ return 4.0f * x.x * x.y; }}
'''
"""


def ours(n):
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "cases.toml"
        f.write_text(OURS.format(n=n))
        subprocess.run([sys.executable, "-m", "harness", "run", str(f), "--json", str(Path(d) / "r.json")],
                       capture_output=True, text=True)
        r = json.loads((Path(d) / "r.json").read_text())
    return [{"case": c["id"], "samples": c["samples"], "verdict": c["verdict"],
             "failed": [k["name"] for k in c["checks"] if k["outcome"] == "fail"],
             "p": {k["name"]: k["p_value"] for k in c["checks"] if k["p_value"] is not None},
             "detectable_density_error": c["detectable_density_error"]} for c in r["cases"]]


if __name__ == "__main__":
    out = {"mitsuba": [mitsuba("cone (correct)", SphericalDomain(), cone_sample, cone_pdf),
                       mitsuba("square 4xy shifted by 1/4096", PlanarDomain(mi.ScalarBoundingBox2f([0, 0], [1, 1])),
                               square_sample, square_pdf)],
           "ours_1e6": ours(10 ** 6), "ours_1e8": ours(10 ** 8)}
    print(json.dumps(out, indent=1))
