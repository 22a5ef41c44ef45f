"""kernels/transport/sampling.h, phase.h and spherical.h through the samplers suite's own
sources (harness/suites/samplers/*.cl), each built as the sampler family builds it (rng.h and
mathf.h first, LANES = 1, -D defines) inside a small kernel of this file: every sample finite and
a unit vector, its density the pdf at it, the pdf integrating to its closed form by stratified
quadrature, and a coarse Pearson χ² of 2^22 samples. A few of the broken twins' knobs must fail
the same checks, so the checks can fail. And the shared functions give the same bits at
LANES = 16 (the renderer's width) as at LANES = 1 (the suite's)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from harness.core.device import KERNEL_DIR

SOURCES = Path(__file__).resolve().parents[2] / "harness" / "suites" / "samplers"
N = 1 << 22

WRAP = """
#include "rng.h"
#include "mathf.h"
#define REAL2 MCH_PASTE(REAL, 2)
#define REAL3 MCH_PASTE(REAL, 3)
#include "%s"
#if REAL_IS_DOUBLE
typedef double4 real4;
#else
typedef float4 real4;
#endif
__kernel void draw(__global const REAL2 *u, __global real4 *out) {
  size_t i = get_global_id(0);
  REAL d = -1.0f;
#if SQUARE
  REAL2 x = sample(u[i], &d);
  out[i] = (real4)(x, 0.0f, d);
#elif WEIGHTED
  REAL wt;
  REAL3 x = sample(u[i], &d, &wt);
  out[i] = (real4)(x, d);
#else
  REAL3 x = sample(u[i], &d);
  out[i] = (real4)(x, d);
#endif
}
__kernel void density(__global const real4 *x, __global REAL *out) {
  size_t i = get_global_id(0);
#if SQUARE
  out[i] = pdf(x[i].xy);
#else
  out[i] = pdf(x[i].xyz);
#endif
}
"""


def _defines(d: dict) -> list[str]:
    return [f"-D{k}={v}" for k, v in d.items()]


class Sampler:
    def __init__(self, device, file: str, defines: dict, square=False, weighted=False, double=False):
        import pyopencl as cl
        self.cl, self.device, self.square = cl, device, square
        self.real = np.float64 if double else np.float32
        src = WRAP % (SOURCES / file)
        opts = [f"-I{KERNEL_DIR}", "-DLANES=1", f"-DREAL_IS_DOUBLE={int(double)}", f"-DSQUARE={int(square)}",
                f"-DWEIGHTED={int(weighted)}", *_defines(defines)]
        self.prg = cl.Program(device.context, src).build(opts)

    def _run(self, name, inp, n):
        cl = self.cl
        mf = cl.mem_flags
        ctx, q = self.device.context, self.device.queue
        bi = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(inp))
        out = np.empty((n, 4) if name == "draw" else n, self.real)
        bo = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
        getattr(self.prg, name)(q, (n,), None, bi, bo)
        cl.enqueue_copy(q, out, bo)
        return out

    def draw(self, n=N, seed=1):
        """samples (n × 3, or n × 2 on the square) and their densities, from uniforms as the
        harness makes them (24 bits, the lowest set)"""
        bits = 53 if self.real is np.float64 else 24
        u = ((np.random.default_rng(seed).integers(0, 1 << bits, (n, 2)) | 1) * 2.0 ** -bits).astype(self.real)
        out = self._run("draw", u, n)
        return (out[:, :2] if self.square else out[:, :3]), out[:, 3]

    def pdf(self, x):
        x = np.asarray(x, self.real)
        pad = np.zeros((len(x), 4), self.real)
        pad[:, : x.shape[1]] = x
        return self._run("density", pad, len(x)).astype(np.float64)


def _frame(axis):
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    t = np.cross(n, a)
    t /= np.linalg.norm(t)
    return t, np.cross(n, t), n


def cap_cells(axis, cos_max, k_cos=32, k_phi=32, sub=24, cos_edges=None):
    """cells of the cap cos θ ≥ cos_max about axis: k_cos steps in cos θ (equal, or cos_edges
    from 1 down to cos_max), k_phi in φ, and sub × sub jittered points in each:
    (points [k, sub², 3], each cell's solid angle)"""
    rng = np.random.default_rng(5)
    t, b, n = _frame(axis)
    edges = np.linspace(1, cos_max, k_cos + 1) if cos_edges is None else np.asarray(cos_edges, float)
    i = (np.arange(k_cos * sub)[:, None] + rng.random((k_cos * sub, k_phi * sub))) / sub
    j = (np.arange(k_phi * sub)[None, :] + rng.random((k_cos * sub, k_phi * sub))) / (k_phi * sub)
    c = np.interp(i, np.arange(k_cos + 1), edges)
    s, phi = np.sqrt(np.maximum(0, 1 - c * c)), 2 * np.pi * j
    p = (s * np.cos(phi))[..., None] * t + (s * np.sin(phi))[..., None] * b + c[..., None] * n
    p = p.reshape(k_cos, sub, k_phi, sub, 3).transpose(0, 2, 1, 3, 4).reshape(k_cos * k_phi, sub * sub, 3)
    return p, np.repeat(2 * np.pi * -np.diff(edges) / k_phi, k_phi)


def cap_bin(x, axis, cos_max, k_cos=32, k_phi=32, cos_edges=None):
    """each direction's cell of cap_cells (-1 outside the cap)"""
    t, b, n = _frame(axis)
    x = x.astype(np.float64)
    c, ph = x @ n, np.arctan2(x @ b, x @ t) % (2 * np.pi)
    edges = np.linspace(1, cos_max, k_cos + 1) if cos_edges is None else np.asarray(cos_edges, float)
    ic = np.searchsorted(-edges, -c, side="right") - 1
    ip = np.minimum(np.floor(ph / (2 * np.pi) * k_phi).astype(int), k_phi - 1)
    return np.where((ic >= 0) & (ic < k_cos) & (c >= cos_max), ic * k_phi + ip, -1)


def chi2_p(observed, expected, outside=0, expected_outside=0.0):
    """Pearson's p-value, cells with E < 5 pooled with the mass outside the cells"""
    keep = expected >= 5
    o = np.append(observed[keep], observed[~keep].sum() + outside)
    e = np.append(expected[keep], expected[~keep].sum() + expected_outside)
    if e[-1] < 5:
        o, e = o[:-1], e[:-1]
    x2 = float(((o - e) ** 2 / e).sum())
    return float(stats.chi2.sf(x2, len(o) - 1))


def density_errors(s: Sampler, x, d):
    """samples whose density is not the pdf at them: relative 1e-3, plus how far the pdf moves
    when the direction's length is off by 8 rounding errors, as a float unit vector's is (HG at
    |g| = 0.99 changes by 3e4 per unit of cos θ at its peak: a float direction pins its pdf only
    to about 5e-3, which is rounding, not a wrong density)"""
    p = s.pdf(x)
    moved = [np.abs(s.pdf(x.astype(np.float64) * (1 + e)) - p) for e in (4.8e-7, -4.8e-7)]
    ok = d > 0
    return ok & (np.abs(p - d) > 1e-3 * d + np.maximum(*moved))


def check_cap(s: Sampler, axis, cos_max, mass=1.0, k=32, sub=32, cos_edges=None, chi2=True):
    """the sampler's samples and pdf in the cap that holds its support: finite unit vectors,
    density = pdf at the sample, ∫pdf = mass, and the χ² p-value of the samples on the cap's
    cells (1 where chi2 is off: slivers, whose cells this crude grid cannot resolve). Cells where
    the pdf jumps or peaks (its sub-points disagree by half) are pooled with what lies outside
    the cap, so the quadrature error stays far below the statistical one where it counts."""
    x, d = s.draw()
    assert np.isfinite(x).all() and np.isfinite(d).all()
    np.testing.assert_allclose(np.linalg.norm(x.astype(np.float64), axis=1), 1, atol=1e-5)
    bad = density_errors(s, x, d)
    assert not bad.any(), f"{bad.sum()} samples whose density is not the pdf, e.g. {x[bad][:3]}, {d[bad][:3]}"
    if not chi2:
        return 1.0
    pts, dw = cap_cells(axis, cos_max, k, k, sub, cos_edges)
    sub_pdf = s.pdf(pts.reshape(-1, 3)).reshape(pts.shape[:2])
    cell = sub_pdf.mean(axis=1) * dw
    assert cell.sum() == pytest.approx(mass, rel=2e-3)
    smooth = sub_pdf.max(axis=1) <= 1.5 * sub_pdf.min(axis=1)
    ok = d > 0
    idx = cap_bin(x[ok], axis, cos_max, k, k, cos_edges)
    obs = np.bincount(idx[idx >= 0], minlength=k * k)
    rest = N - obs[smooth].sum()
    return chi2_p(obs[smooth], N * cell[smooth], rest, N * (1 - cell[smooth].sum()))


def hg_cos_edges(g, k=32):
    """cos θ from 1 down to -1 at equal steps of Henyey–Greenstein's mass (its cdf inverted in double)"""
    if g == 0:
        return np.linspace(1, -1, k + 1)
    xi = np.linspace(1, 0, k + 1)
    sq = (1 - g * g) / (1 - g + 2 * g * xi)
    return np.clip((1 + g * g - sq * sq) / (2 * g), -1, 1)


TILT = (0.48, -0.6, 0.64)      # an axis away from the poles and the frame's switch


@pytest.fixture(scope="module")
def build(device):
    return lambda *a, **k: Sampler(device, *a, **k)


def test_uniform_sphere(build):
    assert check_cap(build("sphere.cl", {}), (0, 0, 1), -1.0) > 1e-4


@pytest.mark.parametrize("n", [(0, 0, 1), (0, 0, -1), TILT])
def test_cosine_hemisphere(build, n):
    s = build("cosine.cl", dict(zip(("NX", "NY", "NZ"), n)))
    assert check_cap(s, n, 0.0) > 1e-4


@pytest.mark.parametrize("half", [0.3, 0.05, 1.5])
def test_cone(build, half):
    s = build("cone.cl", {"HALF_ANGLE": half, "AX": TILT[0], "AY": TILT[1], "AZ": TILT[2]})
    assert check_cap(s, TILT, math.cos(half)) > 1e-4


def test_cone_without_jacobian_fails(build):
    s = build("cone.cl", {"HALF_ANGLE": 0.3, "UNIFORM_THETA": 1})
    assert check_cap(s, (0, 0, 1), math.cos(0.3)) < 1e-6


@pytest.mark.parametrize("r, d", [(1.0, 1.0001), (1.0, 3.0), (1.0, 20.0)])
def test_sphere_light_cone(build, r, d):
    s = build("sphere_light.cl", {"RADIUS": r, "DISTANCE": d, "AX": TILT[0], "AY": TILT[1], "AZ": TILT[2]})
    assert check_cap(s, TILT, math.sqrt(1 - (r / d) ** 2)) > 1e-4


@pytest.mark.parametrize("g", [-0.99, -0.5, -1e-4, 0.0, 1e-4, 0.05, 0.3, 0.9])
def test_henyey_greenstein(build, g):
    s = build("hg.cl", {"G": g, "AX": TILT[0], "AY": TILT[1], "AZ": TILT[2]})
    assert check_cap(s, TILT, -1.0, cos_edges=hg_cos_edges(g)) > 1e-4


def test_henyey_greenstein_peaked_in_double(build):
    """g = ±0.99 as the suite runs them (in float the peak's cos θ has 1,700 levels)"""
    for g in (-0.99, 0.99):
        s = build("hg.cl", {"G": g, "AX": TILT[0], "AY": TILT[1], "AZ": TILT[2]}, double=True)
        assert check_cap(s, TILT, -1.0, cos_edges=hg_cos_edges(g)) > 1e-4


def test_henyey_greenstein_mean_cosine(build):
    """E[cos θ] = g, the defining moment, at the g where the closed form cancels"""
    for g in (1e-4, 0.01, 0.5):
        x, _ = build("hg.cl", {"G": g}).draw()
        m = x[:, 2].astype(np.float64)
        assert abs(m.mean() - g) < 5 * m.std() / math.sqrt(N), g


def test_henyey_greenstein_at_zero_needs_its_case(build):
    x, d = build("hg.cl", {"G": 0.0, "NO_ZERO_CASE": 1}).draw(1 << 12)
    assert not np.isfinite(x).all() or not np.isfinite(d).all()


def test_flipped_hg_sign_is_a_density_error(build):
    s = build("hg.cl", {"G": 0.5, "FLIPPED_SIGN": 1})
    x, d = s.draw(1 << 16)
    assert density_errors(s, x, d).mean() > 0.5


TRIANGLES = {
    "octant": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "sliver": ((1, 0, 0.02), (0, 1, 0.02), (0.7, 0.7, 0.0)),
    "edge-on": ((1, -0.3, 0.3), (1, 0.3, 0.3), (1, 0.0, 0.3003)),
}


def _tri_defines(tri):
    return {f"{v}{c}": x for v, p in zip("ABC", tri) for c, x in zip("XYZ", p)}


def _containing_cap(pts):
    """a cap holding the unit vectors pts (and their spherical hull)"""
    u = np.asarray(pts, float)
    u = u / np.linalg.norm(u, axis=1)[:, None]
    a = u.mean(axis=0)
    a /= np.linalg.norm(a)
    return a, float(np.min(u @ a)) - 1e-3


def solid_angle(*corners):
    """of the convex spherical polygon through corners, in double (fans of Van Oosterom–Strackee)"""
    u = [np.asarray(c, float) / np.linalg.norm(c) for c in corners]
    return sum(2 * np.arctan2(abs(u[0] @ np.cross(b, c)), 1 + u[0] @ b + b @ c + c @ u[0])
               for b, c in zip(u[1:], u[2:]))


@pytest.mark.parametrize("name", list(TRIANGLES))
def test_spherical_triangle(build, name):
    """the octant by χ²; the thin ones (where Arvo's formulas, as published, put 40 % of the
    edge-on triangle's samples outside it in float) by their density and solid angle"""
    tri = TRIANGLES[name]
    s = build("triangle.cl", _tri_defines(tri))
    axis, c = _containing_cap(tri)
    assert check_cap(s, axis, c, chi2=name == "octant") > 1e-4
    np.testing.assert_allclose(1 / s.draw(16)[1], solid_angle(*tri), rtol=1e-3)


def test_triangle_by_area_fails(build):
    s = build("triangle.cl", {**_tri_defines(TRIANGLES["octant"]), "BY_AREA": 1})
    axis, c = _containing_cap(TRIANGLES["octant"])
    assert check_cap(s, axis, c) < 1e-6


RECTANGLES = {
    "near": ((-1, -1, 1), (2, 0, 0), (0, 2, 0)),
    "far": ((-0.5, -0.5, 20), (1, 0, 0), (0, 1, 0)),
    "grazing": ((1, -1, 0.05), (3, 0, 0), (0, 2, 0)),
    "off-axis": ((0.5, 0.2, 1), (0.6, 0.8, 0), (-0.8, 0.6, 0)),
}


def _rect_defines(rect):
    return {k + c: x for k, p in zip(("S", "EX", "EY"), rect) for c, x in zip("XYZ", p)}


@pytest.mark.parametrize("name", list(RECTANGLES))
def test_spherical_rectangle(build, name):
    s0, ex, ey = (np.array(v, float) for v in RECTANGLES[name])
    s = build("rectangle.cl", _rect_defines(RECTANGLES[name]))
    corners = [s0, s0 + ex, s0 + ex + ey, s0 + ey]
    axis, c = _containing_cap(corners)
    assert check_cap(s, axis, c, chi2=name != "grazing") > 1e-4
    # Ω as the sum of four angles less 2π: relative 2e-5 far, 5e-5 grazing in float
    np.testing.assert_allclose(1 / s.draw(16)[1], solid_angle(*corners), rtol=1e-4)


def test_square_4xy(build):
    s = build("square.cl", {}, square=True)
    x, d = s.draw()
    assert ((x >= 0) & (x < 1)).all()
    np.testing.assert_allclose(s.pdf(x), d, rtol=1e-6)
    k = 64
    e = np.diff(np.linspace(0, 1, k + 1) ** 2)
    obs = np.histogram2d(x[:, 0], x[:, 1], k, [[0, 1], [0, 1]])[0].ravel()
    assert chi2_p(obs, N * np.outer(e, e).ravel()) > 1e-4


def test_concentric_disk(build):
    s = build("disk.cl", {}, square=True)
    x, d = s.draw()
    assert ((x >= 0) & (x < 1)).all()
    np.testing.assert_allclose(s.pdf(x), d)
    k = 32
    r2 = ((x.astype(np.float64) - 0.5) ** 2).sum(axis=1) * 4     # uniform on the disk: r² uniform
    ph = np.arctan2(x[:, 1] - 0.5, x[:, 0] - 0.5) % (2 * np.pi)
    obs = np.histogram2d(r2, ph, k, [[0, 1], [0, 2 * np.pi]])[0].ravel()
    assert chi2_p(obs, np.full(k * k, N / k / k)) > 1e-4


def test_mixture_weight_is_eval_over_density(device):
    s = Sampler(device, "mixture.cl", {"KD": 0.5, "KS": 0.3, "G": 0.8, "COS_I": 0.6}, weighted=True)
    assert check_cap(s, (0, 0, 1), -1.0) > 1e-4


LANE_KERNEL = """
#include "rng.h"
#include "mathf.h"
#define HAS_HG 1
#include "transport/phase.h"
#include "transport/spherical.h"
__kernel void run(__global const float *u, __global float *out) {
  size_t i = get_global_id(0);
  fv u1 = VLOAD(i, u), u2 = VLOAD(i, u + %(n)d), g = VLOAD(i, u + 2 * %(n)d) * 1.98f - 0.99f, pdf, a, b, c, area;
  v3 axis = normalize3(V3(u2 - 0.5f, u1 - 0.5f, (fv)(0.3f)));
  v3 r[7];
  /* the renderer's: the same bits at any width */
  r[0] = sample_cone(axis, u2 * 0.99f, u1, u2);
  r[1] = sample_phase(axis, select(g, (fv)(0.0f), u1 < 0.1f), u1, u2, &pdf);
  concentric_disk(2.0f * u1 - 1.0f, 2.0f * u2 - 1.0f, &a, &b);
  r[2] = V3(a, b, pdf);
  r[3] = sample_cosine_hemisphere(axis, u1, u2, &c);
  r[3].x += c + phase_eval(u1 * 2.0f - 1.0f, g);
  /* spherical.h's call atan2 and acos, whose vector builtins round differently from the scalar */
  r[4] = sample_spherical_triangle(splat3(1.0f, 0.0f, 0.0f), splat3(0.0f, 1.0f, 0.0f), axis, u1, u2, &area);
  sph_rect_t q = spherical_rectangle(splat3(0.0f, 0.0f, 0.0f), madd3(axis, (fv)(2.0f), splat3(-0.5f, -0.5f, 0.0f)),
                                     splat3(1.0f, 0.0f, 0.0f), splat3(0.0f, 1.0f, 0.0f));
  r[5] = sample_spherical_rectangle(&q, u1, u2);
  r[6] = V3(area, q.S, (fv)(0.0f));
  for (int k = 0; k < 7; ++k) {
    VSTORE(r[k].x, i, out + (3 * k) * %(n)d);
    VSTORE(r[k].y, i, out + (3 * k + 1) * %(n)d);
    VSTORE(r[k].z, i, out + (3 * k + 2) * %(n)d);
  }
}
"""


def test_same_bits_at_every_lane_count(device):
    """The suite runs the shared functions at LANES = 1, the renderer at 16: the renderer's give
    the same bits, spherical.h's agree to rounding."""
    import pyopencl as cl
    n = 1 << 14
    u = ((np.random.default_rng(2).integers(0, 1 << 24, 3 * n) | 1) * 2.0 ** -24).astype(np.float32)
    outs = []
    for lanes in (1, 16):
        vl = "" if lanes == 1 else str(lanes)
        macros = (f"-DVLOAD(i,p)=vload{vl}(i,p)" if lanes > 1 else "-DVLOAD(i,p)=(p)[i]",
                  f"-DVSTORE(x,i,p)=vstore{vl}(x,i,p)" if lanes > 1 else "-DVSTORE(x,i,p)=((p)[i]=(x))")
        prg = cl.Program(device.context, LANE_KERNEL % {"n": n}).build(
            [f"-I{KERNEL_DIR}", f"-DLANES={lanes}", "-DREAL_IS_DOUBLE=0", *macros])
        mf = cl.mem_flags
        bu = cl.Buffer(device.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=u)
        out = np.empty(21 * n, np.float32)
        bo = cl.Buffer(device.context, mf.WRITE_ONLY, out.nbytes)
        prg.run(device.queue, (n // lanes,), None, bu, bo)
        cl.enqueue_copy(device.queue, out, bo)
        outs.append(out.reshape(21, n))
    assert np.isfinite(outs[0]).all()
    np.testing.assert_array_equal(outs[0][:12], outs[1][:12])
    np.testing.assert_allclose(outs[0][12:], outs[1][12:], rtol=1e-5, atol=1e-6)
