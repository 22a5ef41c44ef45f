"""kernels/transport/microfacet.h against a NumPy model of Mitsuba 3's microfacet BSDFs, at
LANES = 1 and 8: values at a table of directions; ∫D(m) cos θ_m dm = 1 and ∫D_wi(m) dm = 1 by
quadrature; reciprocity (the dielectric's with its η²); weight·pdf = eval and pdf = pdf() at
samples; and the mean sample weight against the albedo by quadrature, which only a sampler
drawing from its pdf meets. The knobs of the broken twins must move what they break."""
import numpy as np
import pytest

from harness.core.device import KERNEL_DIR

N_IN = 20       # wi, wo, u (3 each), alpha_u, alpha_v, ggx, dielectric eta, conductor eta (3), k (3), radiance
OUTS = ("D", "G1", "G", "vpdf", "mx", "my", "mz", "mpdf",
        "ce0", "ce1", "ce2", "cpdf", "cwx", "cwy", "cwz", "cspdf", "cw0", "cw1", "cw2",
        "de", "dpdf", "dwx", "dwy", "dwz", "dspdf", "dw", "drefl", "deti")

SOURCE = r"""
#include "rng.h"
#include "transport/microfacet.h"
#if LANES == 1
#define LOAD(p) (*(p))
#define STORE(v, p) (*(p) = (v))
#else
#define LOAD(p) MCH_PASTE(vload, LANES)(0, p)
#define STORE(v, p) MCH_PASTE(vstore, LANES)(v, 0, p)
#endif
#define IN(c) LOAD(in + (c) * n + i)
#define OUT(c, v) STORE(v, out + (c) * n + i)
__kernel void probe(__global const float *in, __global float *out, int n) {
  int i = get_global_id(0) * LANES;
  v3 wi = V3(IN(0), IN(1), IN(2)), wo = V3(IN(3), IN(4), IN(5));
  fv u0 = IN(6), u1 = IN(7), u2 = IN(8);
  microfacet_t d;
  d.alpha_u = IN(9); d.alpha_v = IN(10); d.ggx = IN(11) != 0.0f;
  fv eta = IN(12);
  v3 ce = V3(IN(13), IN(14), IN(15)), ck = V3(IN(16), IN(17), IN(18));
  int radiance = in[19 * n] != 0.0f;
  OUT(0, microfacet_D(d, wi));
  OUT(1, smith_G1(d, wi, wo));
  OUT(2, smith_G(d, wi, wo, normalize3(add3(wi, wo))));
  OUT(3, visible_normal_pdf(d, wi, wo));
  fv p;
  v3 m = sample_visible_normal(d, wi, u0, u1, &p);
  OUT(4, m.x); OUT(5, m.y); OUT(6, m.z); OUT(7, p);
  v3 e = roughconductor_eval(d, ce, ck, wi, wo);
  OUT(8, e.x); OUT(9, e.y); OUT(10, e.z);
  OUT(11, roughconductor_pdf(d, wi, wo));
  v3 w, s = roughconductor_sample(d, ce, ck, wi, u0, u1, &w, &p);
  OUT(12, w.x); OUT(13, w.y); OUT(14, w.z); OUT(15, p); OUT(16, s.x); OUT(17, s.y); OUT(18, s.z);
  OUT(19, roughdielectric_eval(d, eta, wi, wo, radiance));
  OUT(20, roughdielectric_pdf(d, eta, wi, wo));
  mv r;
  fv eti, dw = roughdielectric_sample(d, eta, wi, u2, u0, u1, radiance, &w, &p, &r, &eti);
  OUT(21, w.x); OUT(22, w.y); OUT(23, w.z); OUT(24, p); OUT(25, dw);
  OUT(26, select((fv)(0.0f), (fv)(1.0f), r)); OUT(27, eti);
}
"""

_PROGRAMS = {}


def program(device, lanes, defines=()):
    import pyopencl as cl
    key = (lanes, defines)
    if key not in _PROGRAMS:
        opts = [f"-I{KERNEL_DIR}", f"-I{KERNEL_DIR / 'transport'}", f"-DLANES={lanes}"]
        _PROGRAMS[key] = cl.Program(device.context, SOURCE).build(opts + [f"-D{d}" for d in defines])
    return _PROGRAMS[key]


def probe(device, lanes, wi, wo, u=None, alpha=(0.3, 0.3), ggx=True, eta=1.5,
          ceta=(0.2, 0.9, 1.1), ck=(3.9, 2.4, 2.3), radiance=True, defines=()):
    """every OUTS column at the rows of wi, wo (n × 3), u (n × 3)"""
    import pyopencl as cl
    wi, wo = np.atleast_2d(wi), np.atleast_2d(wo)
    n0 = max(len(wi), len(wo))
    n = -(-n0 // 16) * 16
    cols = np.zeros((N_IN, n), np.float32)
    cols[0:3, :n0] = np.broadcast_to(wi, (n0, 3)).T
    cols[3:6, :n0] = np.broadcast_to(wo, (n0, 3)).T
    cols[0:6, n0:] = cols[0:6, :1]
    cols[6:9] = 0.5 if u is None else np.pad(np.asarray(u).T, ((0, 0), (0, n - n0)), constant_values=0.5)
    cols[9], cols[10], cols[11], cols[12] = alpha[0], alpha[1], float(ggx), eta
    cols[13:16] = np.asarray(ceta)[:, None]
    cols[16:19] = np.asarray(ck)[:, None]
    cols[19] = float(radiance)
    mf = cl.mem_flags
    bi = cl.Buffer(device.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=cols)
    out = np.empty((len(OUTS), n), np.float32)
    bo = cl.Buffer(device.context, mf.WRITE_ONLY, out.nbytes)
    cl.Kernel(program(device, lanes, tuple(defines)), "probe")(device.queue, (n // lanes,), None, bi, bo, np.int32(n))
    cl.enqueue_copy(device.queue, out, bo)
    return {k: out[j, :n0].astype(np.float64) for j, k in enumerate(OUTS)}


# ---- the NumPy model (float64), Mitsuba's formulas with Beckmann's exact Λ ----
def _D(m, au, av, ggx):
    x, y, z = m[..., 0], m[..., 1], m[..., 2]
    with np.errstate(all="ignore"):
        if ggx:
            d = 1 / (np.pi * au * av * ((x / au) ** 2 + (y / av) ** 2 + z * z) ** 2)
        else:
            d = np.exp(-((x / au) ** 2 + (y / av) ** 2) / z ** 2) / (np.pi * au * av * z ** 4)
    return np.where(d * z > 1e-20, d, 0.0)          # Mitsuba's cut


def _lambda(v, au, av, ggx):
    from scipy.special import erf
    t = ((au * v[..., 0]) ** 2 + (av * v[..., 1]) ** 2) / v[..., 2] ** 2
    with np.errstate(all="ignore"):
        if ggx:
            lam = (np.sqrt(1 + t) - 1) / 2
        else:
            a = 1 / np.sqrt(t)
            lam = (erf(a) - 1) / 2 + np.exp(-a * a) / (2 * a * np.sqrt(np.pi))
    return np.where(t == 0, 0.0, lam)


def _G1(v, m, au, av, ggx):
    g = 1 / (1 + _lambda(v, au, av, ggx))
    return np.where(np.sum(v * m, -1) * v[..., 2] > 0, g, 0.0)


def _fresnel_conductor(c, eta, k):
    c2 = c * c
    s2 = 1 - c2
    t1 = eta ** 2 - k ** 2 - s2
    a2b2 = np.sqrt(t1 ** 2 + 4 * k ** 2 * eta ** 2)
    a = np.sqrt(np.maximum(0.5 * (a2b2 + t1), 0))
    rs = (a2b2 + c2 - 2 * c * a) / (a2b2 + c2 + 2 * c * a)
    rp = rs * (a2b2 * c2 + s2 ** 2 - 2 * c * a * s2) / (a2b2 * c2 + s2 ** 2 + 2 * c * a * s2)
    return 0.5 * (rs + rp)


def _fresnel(c, eta):
    """the exact unpolarised dielectric F from the complex amplitudes"""
    e = np.where(c >= 0, eta, 1 / eta)          # η_t / η_i
    ci = np.abs(c)
    st2 = (1 - ci ** 2) / e ** 2
    ct = np.sqrt(np.maximum(1 - st2, 0))
    rs = (ci - e * ct) / (ci + e * ct)
    rp = (e * ci - ct) / (e * ci + ct)
    return np.where(st2 >= 1, 1.0, 0.5 * (rs ** 2 + rp ** 2))


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def conductor_eval(wi, wo, au, av, ggx, eta, k):
    h = _unit(wi + wo)
    D = _D(h, au, av, ggx)
    G = _G1(wi, h, au, av, ggx) * _G1(wo, h, au, av, ggx)
    F = _fresnel_conductor(np.sum(wi * h, -1)[:, None], np.asarray(eta), np.asarray(k))
    ok = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    return np.where(ok[:, None], F * (D * G / (4 * wi[:, 2]))[:, None], 0.0)


def conductor_pdf(wi, wo, au, av, ggx):
    h = _unit(wi + wo)
    ok = (wi[:, 2] > 0) & (wo[:, 2] > 0) & (np.sum(wi * h, -1) > 0) & (np.sum(wo * h, -1) > 0)
    return np.where(ok, _D(h, au, av, ggx) * _G1(wi, h, au, av, ggx) / (4 * wi[:, 2]), 0.0)


def _dielectric_half(wi, wo, eta):
    refl = wi[:, 2] * wo[:, 2] > 0
    e = np.where(wi[:, 2] > 0, eta, 1 / eta)
    m = _unit(wi + wo * np.where(refl, 1, e)[:, None])
    return m * np.sign(m[:, 2])[:, None], refl, e


def dielectric_eval(wi, wo, au, av, ggx, eta, radiance=True):
    m, refl, e = _dielectric_half(wi, wo, eta)
    D = _D(m, au, av, ggx)
    G = _G1(wi, m, au, av, ggx) * _G1(wo, m, au, av, ggx)
    cim, com = np.sum(wi * m, -1), np.sum(wo * m, -1)
    F = _fresnel(cim, eta)
    fr = F * D * G / (4 * np.abs(wi[:, 2]))
    scale = 1 / e ** 2 if radiance else 1.0
    ft = np.abs(scale * (1 - F) * D * G * e * e * cim * com / (wi[:, 2] * (cim + e * com) ** 2))
    return np.where(refl, fr, ft)


def dielectric_pdf(wi, wo, au, av, ggx, eta):
    m, refl, e = _dielectric_half(wi, wo, eta)
    cim, com = np.sum(wi * m, -1), np.sum(wo * m, -1)
    ok = (cim * wi[:, 2] > 0) & (com * wo[:, 2] > 0)
    wiu = wi * np.sign(wi[:, 2])[:, None]
    vis = _D(m, au, av, ggx) * _G1(wiu, m, au, av, ggx) * np.abs(np.sum(wiu * m, -1)) / wiu[:, 2]
    F = _fresnel(cim, eta)
    jac = np.where(refl, 1 / (4 * np.abs(com)), np.abs(e * e * com / (cim + e * com) ** 2))
    return np.where(ok, vis * np.where(refl, F, 1 - F) * jac, 0.0)


def _dirs(rng, n, lower=False):
    z = rng.uniform(0.02, 1, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), -z if lower else z], 1)


def normal_grid(alpha, n_psi=256, n_phi=96):
    """quadrature nodes m on the upper hemisphere and weights per solid angle, dense where a
    lobe of roughness alpha is: θ = atan(α tan ψ), Gauss-Legendre in ψ, trapezoid in φ"""
    x, w = np.polynomial.legendre.leggauss(n_psi)
    psi = (x + 1) * np.pi / 4
    wpsi = w * np.pi / 4
    theta = np.arctan(alpha * np.tan(psi))
    dtheta = alpha / np.cos(psi) ** 2 / (1 + (alpha * np.tan(psi)) ** 2)
    phi = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    T, P = np.meshgrid(theta, phi, indexing="ij")
    W = (wpsi * dtheta * np.sin(theta))[:, None] * np.full(n_phi, 2 * np.pi / n_phi)
    m = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    return m, W.reshape(-1)


SLOW_LANES = [pytest.param(1, marks=pytest.mark.slow), 8]
CASES = [((0.3, 0.3), True), ((0.1, 0.1), True), ((0.5, 0.15), True), ((0.3, 0.3), False), ((0.2, 0.45), False)]


@pytest.mark.parametrize("lanes", [1, 8])
@pytest.mark.parametrize("alpha,ggx", CASES)
def test_values_at_a_table_of_directions(device, lanes, alpha, ggx):
    rng = np.random.default_rng(1)
    wi, wo = _dirs(rng, 200), _dirs(rng, 200)
    au, av = alpha
    got = probe(device, lanes, wi, wo, alpha=alpha, ggx=ggx)
    np.testing.assert_allclose(got["D"], _D(wi, au, av, ggx), rtol=2e-5, atol=1e-30)
    m = _unit(wi + wo)
    np.testing.assert_allclose(got["G1"], _G1(wi, wo, au, av, ggx), rtol=2e-5, atol=1e-6)
    np.testing.assert_allclose(got["G"], _G1(wi, m, au, av, ggx) * _G1(wo, m, au, av, ggx), rtol=2e-5, atol=1e-6)
    ce = conductor_eval(wi, wo, au, av, ggx, (0.2, 0.9, 1.1), (3.9, 2.4, 2.3))
    np.testing.assert_allclose(np.stack([got["ce0"], got["ce1"], got["ce2"]], 1), ce, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(got["cpdf"], conductor_pdf(wi, wo, au, av, ggx), rtol=1e-4, atol=1e-7)
    for lower in (False, True):       # reflection and refraction, from outside
        wo2 = _dirs(rng, 200, lower)
        got = probe(device, lanes, wi, wo2, alpha=alpha, ggx=ggx)
        np.testing.assert_allclose(got["de"], dielectric_eval(wi, wo2, au, av, ggx, 1.5), rtol=2e-4, atol=1e-7)
        np.testing.assert_allclose(got["dpdf"], dielectric_pdf(wi, wo2, au, av, ggx, 1.5), rtol=2e-4, atol=1e-7)
        wi2 = -wi                     # and from inside
        got = probe(device, lanes, wi2, -wo2, alpha=alpha, ggx=ggx)
        np.testing.assert_allclose(got["de"], dielectric_eval(wi2, -wo2, au, av, ggx, 1.5), rtol=2e-4, atol=1e-7)
        np.testing.assert_allclose(got["dpdf"], dielectric_pdf(wi2, -wo2, au, av, ggx, 1.5), rtol=2e-4, atol=1e-7)


@pytest.mark.parametrize("lanes", [1, 8])
@pytest.mark.parametrize("alpha,ggx", CASES)
def test_normals_and_visible_normals_integrate_to_one(device, lanes, alpha, ggx):
    m, w = normal_grid(min(alpha))
    got = probe(device, lanes, m, m, alpha=alpha, ggx=ggx)
    assert np.sum(got["D"] * m[:, 2] * w) == pytest.approx(1, abs=2e-4)
    for theta in (0.0, 0.7, 1.3, 1.55):
        wi = np.array([[np.sin(theta) * np.cos(0.4), np.sin(theta) * np.sin(0.4), np.cos(theta)]])
        got = probe(device, lanes, np.repeat(wi, len(m), 0), m, alpha=alpha, ggx=ggx)
        assert np.sum(got["vpdf"] * w) == pytest.approx(1, abs=2e-3), theta


def _lanes_sample(device, lanes, wi, alpha, ggx, n, seed, **kw):
    rng = np.random.default_rng(seed)
    u = rng.random((n, 3))
    return probe(device, lanes, np.repeat(wi[None], n, 0), np.repeat(wi[None], n, 0), u=u, alpha=alpha, ggx=ggx, **kw)


@pytest.mark.parametrize("lanes", [1, 8])
@pytest.mark.parametrize("alpha,ggx", CASES)
def test_reciprocity(device, lanes, alpha, ggx):
    rng = np.random.default_rng(2)
    wi, wo = _dirs(rng, 300), _dirs(rng, 300)
    a = probe(device, lanes, wi, wo, alpha=alpha, ggx=ggx)
    b = probe(device, lanes, wo, wi, alpha=alpha, ggx=ggx)
    np.testing.assert_allclose(a["ce1"] / wo[:, 2], b["ce1"] / wi[:, 2], rtol=1e-4, atol=1e-6)
    eta = 1.5
    wt = _dirs(rng, 300, lower=True)      # wi outside (η 1), wt inside (η 1.5)
    for radiance, (ni, no) in ((True, (1.0, eta)), (False, (eta, 1.0))):
        a = probe(device, lanes, wi, wt, alpha=alpha, ggx=ggx, eta=eta, radiance=radiance)
        b = probe(device, lanes, wt, wi, alpha=alpha, ggx=ggx, eta=eta, radiance=radiance)
        fa, fb = a["de"] / np.abs(wt[:, 2]), b["de"] / wi[:, 2]
        assert np.max(fa) > 0
        # radiance: f(wi,wo)/η_wi² = f(wo,wi)/η_wo²; importance: /η_wo², /η_wi²
        np.testing.assert_allclose(fa / ni ** 2, fb / no ** 2, rtol=2e-4, atol=1e-6)


@pytest.mark.parametrize("lanes", SLOW_LANES)
@pytest.mark.parametrize("alpha,ggx", CASES)
def test_samples_carry_eval_over_pdf(device, lanes, alpha, ggx):
    for theta in (0.0, 0.6, 1.2, 1.5):
        wi = np.array([np.sin(theta) * np.cos(1.0), np.sin(theta) * np.sin(1.0), np.cos(theta)])
        for side in (1, -1):
            s = _lanes_sample(device, lanes, wi * side, alpha, ggx, 4096, 5)
            wo = np.stack([s["dwx"], s["dwy"], s["dwz"]], 1)
            ok = s["dspdf"] > 0
            assert ok.mean() > 0.5
            assert np.all(s["dw"][~ok] == 0)
            back = probe(device, lanes, np.repeat(wi[None] * side, ok.sum(), 0), wo[ok], alpha=alpha, ggx=ggx)
            np.testing.assert_allclose(s["dspdf"][ok], back["dpdf"], rtol=2e-4, atol=1e-6)
            np.testing.assert_allclose(s["dw"][ok] * s["dspdf"][ok], back["de"], rtol=2e-4, atol=1e-6)
        s = _lanes_sample(device, lanes, wi, alpha, ggx, 4096, 6)
        wo = np.stack([s["cwx"], s["cwy"], s["cwz"]], 1)
        ok = s["cspdf"] > 0
        back = probe(device, lanes, np.repeat(wi[None], ok.sum(), 0), wo[ok], alpha=alpha, ggx=ggx)
        np.testing.assert_allclose(s["cspdf"][ok], back["cpdf"], rtol=2e-4, atol=1e-6)
        np.testing.assert_allclose(s["cw1"][ok] * s["cspdf"][ok], back["ce1"], rtol=2e-4, atol=1e-6)
        np.testing.assert_allclose(s["mpdf"], probe(device, lanes, np.repeat(wi[None], 4096, 0),
                                                    np.stack([s["mx"], s["my"], s["mz"]], 1),
                                                    alpha=alpha, ggx=ggx)["vpdf"], rtol=1e-3, atol=1e-5)


def _albedo(device, lanes, wi, alpha, ggx, **kw):
    """∫ eval dωo by quadrature over normals: the conductor's (F = 1), and the dielectric's
    (reflection plus refraction, importance: its ∫ is ≤ 1 and 1 at α → 0)"""
    m, w = normal_grid(min(alpha), 384, 128)
    wim = np.repeat(wi[None], len(m), 0)
    cim = np.sum(wim * m, -1)
    wr = 2 * cim[:, None] * m - wim
    c = probe(device, lanes, wim, wr, alpha=alpha, ggx=ggx, ceta=(0, 0, 0), ck=(1, 1, 1), **kw)
    conductor = np.sum(np.where(wr[:, 2] > 0, c["ce1"] * 4 * np.abs(np.sum(wr * m, -1)), 0) * w)
    eta = 1.5
    e = eta if wi[2] > 0 else 1 / eta
    mu = m * np.sign(wi[2])
    cim = np.sum(wim * mu, -1)
    ct2 = 1 - (1 - cim ** 2) / e ** 2
    ok = ct2 > 0
    ct = -np.sign(cim) * np.sqrt(np.maximum(ct2, 0))
    wt = (cim / e + ct)[:, None] * mu - wim / e
    wr = 2 * cim[:, None] * mu - wim
    r = probe(device, lanes, wim, wr, alpha=alpha, ggx=ggx, eta=eta, radiance=False)
    t = probe(device, lanes, wim, wt, alpha=alpha, ggx=ggx, eta=eta, radiance=False)
    com = np.sum(wt * mu, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        jac_t = np.abs((cim + e * com) ** 2 / (e * e * com))
    # a wo on the other lobe's side is the other lobe's value at another normal: left out
    rok = wr[:, 2] * wi[2] > 0
    ok &= wt[:, 2] * wi[2] < 0
    dielectric = (np.sum(np.where(rok, r["de"] * 4 * np.abs(np.sum(wr * mu, -1)), 0) * w)
                  + np.sum(np.where(ok, t["de"] * np.where(ok, jac_t, 0), 0) * w))
    return conductor, dielectric


@pytest.mark.parametrize("lanes", SLOW_LANES)
@pytest.mark.parametrize("alpha,ggx", CASES)
def test_mean_weight_is_the_albedo(device, lanes, alpha, ggx):
    n = 1 << 17
    for theta in (0.3, 1.2):
        wi = np.array([np.sin(theta) * np.cos(0.5), np.sin(theta) * np.sin(0.5), np.cos(theta)])
        for side in (1, -1):
            cond, diel = _albedo(device, lanes, wi * side, alpha, ggx)
            assert diel <= 1 + 1e-3
            s = _lanes_sample(device, lanes, wi * side, alpha, ggx, n, 7, radiance=False, ceta=(0, 0, 0), ck=(1, 1, 1))
            assert np.mean(s["dw"]) == pytest.approx(diel, abs=5 * np.std(s["dw"]) / np.sqrt(n) + 1e-4)
            if side == 1:
                assert cond <= 1 + 1e-3
                assert np.mean(s["cw1"]) == pytest.approx(cond, abs=5 * np.std(s["cw1"]) / np.sqrt(n) + 1e-4)


def test_the_perfect_conductor_reflects_everything(device):
    """eta = 0, k = 1 (Mitsuba's material = "none") is F = 1 at every angle"""
    rng = np.random.default_rng(3)
    wi, wo = _dirs(rng, 64), _dirs(rng, 64)
    got = probe(device, 8, wi, wo, ceta=(0, 0, 0), ck=(1, 1, 1))
    np.testing.assert_allclose(got["ce1"], conductor_eval(wi, wo, 0.3, 0.3, True, (0,) * 3, (1,) * 3)[:, 1], rtol=1e-4)
    np.testing.assert_allclose(_fresnel_conductor(np.linspace(0, 1, 9), 0.0, 1.0), 1, rtol=1e-12)


def test_the_twins_knobs_break_what_they_name(device):
    rng = np.random.default_rng(4)
    wi, wo, wt = _dirs(rng, 256), _dirs(rng, 256), _dirs(rng, 256, lower=True)
    good = probe(device, 8, wi, wo)
    hc = probe(device, 8, wi, wo, defines=("MICROFACET_G=1",))
    assert np.median(hc["ce1"] / np.where(good["ce1"] > 0, good["ce1"], np.nan)) > 1.001
    good = probe(device, 8, wi, wt)
    jac = probe(device, 8, wi, wt, defines=("MICROFACET_JACOBIAN=1",))
    np.testing.assert_allclose(jac["de"][good["de"] > 0] * 1.5 ** 2, good["de"][good["de"] > 0], rtol=1e-4)
    side = probe(device, 8, -wi, -wt, defines=("MICROFACET_FRESNEL_SIDE=1",))
    good = probe(device, 8, -wi, -wt)
    assert np.max(np.abs(side["de"] - good["de"])) > 1e-2


def test_double_precision_at_one_lane_agrees_with_float(device):
    """the samplers suite's precision = "double" builds microfacet.h with REAL = double at LANES = 1
    (scalar comparisons give int there, which a double's select refuses): it must compile and
    give the float values to float's precision"""
    import pyopencl as cl
    src = r'''
#include "rng.h"
#include "transport/microfacet.h"
__kernel void k(__global const double *in, __global double *out) {
  int i = get_global_id(0);
  microfacet_t d;
  d.alpha_u = 0.3; d.alpha_v = 0.2; d.ggx = i % 2;
  v3 wi = normalize3(V3(in[4 * i], in[4 * i + 1], in[4 * i + 2])), wo;
  fv p, e;
  mv r;
  v3 w = roughconductor_sample(d, V3(0.2, 0.9, 1.1), V3(3.9, 2.4, 2.1), wi, in[4 * i + 3], 0.7, &wo, &p);
  out[4 * i] = w.y * p - roughconductor_eval(d, V3(0.2, 0.9, 1.1), V3(3.9, 2.4, 2.1), wi, wo).y;
  fv dw = roughdielectric_sample(d, 1.5, wi, 0.5, in[4 * i + 3], 0.3, 1, &wo, &p, &r, &e);
  out[4 * i + 1] = dw * p - roughdielectric_eval(d, 1.5, wi, wo, 1);
  out[4 * i + 2] = p - roughdielectric_pdf(d, 1.5, wi, wo);
  out[4 * i + 3] = p;
}
'''
    prg = cl.Program(device.context, src).build([f"-I{KERNEL_DIR}", "-DLANES=1", "-DREAL_IS_DOUBLE=1"])
    rng = np.random.default_rng(8)
    x = np.concatenate([_dirs(rng, 64) * np.where(rng.random(64) < 0.5, 1, -1)[:, None] * [1, 1, 1],
                        rng.random((64, 1))], 1).astype(np.float64)
    x[:32, 2] = np.abs(x[:32, 2])
    mf = cl.mem_flags
    bi = cl.Buffer(device.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=x)
    out = np.empty((64, 4))
    bo = cl.Buffer(device.context, mf.WRITE_ONLY, out.nbytes)
    cl.Kernel(prg, "k")(device.queue, (64,), None, bi, bo)
    cl.enqueue_copy(device.queue, out, bo)
    ok = out[:, 3] > 0                      # the dielectric's samples that did not fail
    assert np.all(np.isfinite(out)) and ok.sum() > 32
    assert np.max(np.abs(out[:, 0])) < 1e-9 and np.max(np.abs(out[ok, 1:3])) < 1e-9
