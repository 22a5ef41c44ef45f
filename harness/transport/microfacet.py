"""Mitsuba 3's rough conductor and rough dielectric in float64 NumPy: the model the truths use
(docs/theory.md §14). Directions are unit vectors (..., 3) in the local frame, z the normal;
`eval` returns f·|cos θo| as Mitsuba's BSDF::eval does, with a trailing axis of channels.

Mitsuba's choices, kept: α is clamped to at least 1e-4; G2 is the separable G1(ωi)·G1(ωo)
(the height-correlated 1/(1 + Λ(ωi) + Λ(ωo)) is an option, for the broken twin); Beckmann's G1
is Mitsuba's rational fit (< 0.35 % from the exact one, which is an option too); a facet seen
from its back (ω·m and cos θ of opposite signs) has G1 = 0. Mitsuba drops D below 1e-20, a
float32 guard that changes nothing at float64 and is left out.

After include/mitsuba/render/microfacet.h, fresnel.h and src/bsdfs/roughconductor.cpp,
roughdielectric.cpp of Mitsuba 3 (Walter et al. 2007; Heitz 2014)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.special import erf

DISTRIBUTIONS = ("ggx", "beckmann")
MASKING = ("separable", "height-correlated")
BECKMANN_G1 = ("mitsuba", "exact")
MIN_ALPHA = 1e-4                # Mitsuba's clamp


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass(frozen=True)
class Microfacet:
    distribution: str = "beckmann"           # Mitsuba's default
    alpha_u: float = 0.1
    alpha_v: float = 0.1
    masking: str = "separable"
    beckmann_g1: str = "mitsuba"

    def __post_init__(self):
        for name, value, allowed in (("distribution", self.distribution, DISTRIBUTIONS),
                                     ("masking", self.masking, MASKING),
                                     ("beckmann_g1", self.beckmann_g1, BECKMANN_G1)):
            if value not in allowed:
                raise ValueError(f"Microfacet: {name} = {value!r}, use one of {', '.join(allowed)}")
        object.__setattr__(self, "alpha_u", max(float(self.alpha_u), MIN_ALPHA))
        object.__setattr__(self, "alpha_v", max(float(self.alpha_v), MIN_ALPHA))

    @property
    def isotropic(self) -> bool:
        return self.alpha_u == self.alpha_v

    def D(self, m):
        """Normal distribution (per steradian of m, projected: ∫ D cos θm dm = 1)."""
        x, y, z = m[..., 0] / self.alpha_u, m[..., 1] / self.alpha_v, m[..., 2]
        z2 = z * z
        with np.errstate(divide="ignore", invalid="ignore"):
            if self.distribution == "beckmann":
                d = np.exp(-(x * x + y * y) / z2) / (math.pi * self.alpha_u * self.alpha_v * z2 * z2)
            else:
                d = 1 / (math.pi * self.alpha_u * self.alpha_v * (x * x + y * y + z2) ** 2)
        return np.where(z > 0, d, 0.0)

    @property
    def kinks(self) -> tuple[float, ...]:
        """Angles θ where G1 is not smooth: Mitsuba's Beckmann fit is 1 from α tan θ = 1/1.6 down."""
        if self.distribution == "beckmann" and self.beckmann_g1 == "mitsuba" and self.isotropic:
            return (math.atan(1 / (1.6 * self.alpha_u)),)
        return ()

    def _tan2_alpha2(self, v):
        """α² tan²θ of v, with α projected on v's azimuth."""
        xy = (self.alpha_u * v[..., 0]) ** 2 + (self.alpha_v * v[..., 1]) ** 2
        with np.errstate(divide="ignore"):
            return xy / (v[..., 2] ** 2)

    def Lambda(self, v):
        """Smith's Λ; for Mitsuba's Beckmann, 1/G1 − 1 of its rational G1."""
        t = self._tan2_alpha2(v)
        if self.distribution == "ggx":
            return (-1 + np.sqrt(1 + t)) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            a = 1 / np.sqrt(t)
            if self.beckmann_g1 == "mitsuba":
                a2 = a * a
                g1 = np.where(a >= 1.6, 1.0, (3.535 * a + 2.181 * a2) / (1 + 2.276 * a + 2.577 * a2))
                lam = 1 / g1 - 1
            else:
                lam = (erf(a) - 1) / 2 + np.exp(-a * a) / (2 * a * math.sqrt(math.pi))
        return np.where(t == 0, 0.0, lam)

    def _faces(self, v, m):
        """Whether m's front is seen from v (Mitsuba's orientation check)."""
        return _dot(v, m) * v[..., 2] > 0

    def G1(self, v, m):
        return np.where(self._faces(v, m), 1 / (1 + self.Lambda(v)), 0.0)

    def G(self, wi, wo, m):
        ok = self._faces(wi, m) & self._faces(wo, m)
        if self.masking == "separable":
            g = 1 / ((1 + self.Lambda(wi)) * (1 + self.Lambda(wo)))
        else:
            g = 1 / (1 + self.Lambda(wi) + self.Lambda(wo))
        return np.where(ok, g, 0.0)


# --- Fresnel ---------------------------------------------------------------------------------

def conductor_fresnel(cos_i, eta, k):
    """Unpolarised reflectance of a conductor of complex index η + iκ (relative to the outside)
    at incidence cos θi >= 0: Fresnel's equations in real arithmetic, as Mitsuba's
    fresnel_conductor (after Moeller, Optics, 1988). Broadcasts cos_i (...) against eta, k
    (channels,) to (..., channels)."""
    c = np.asarray(cos_i, dtype=np.float64)[..., None]
    eta, k = np.asarray(eta, dtype=np.float64), np.asarray(k, dtype=np.float64)
    c2 = c * c
    s2 = 1 - c2
    t1 = eta * eta - k * k - s2
    a2b2 = np.sqrt(t1 * t1 + 4 * eta * eta * k * k)           # |n² − sin²θi|
    a = np.sqrt(np.maximum(0.5 * (a2b2 + t1), 0))             # Re √(n² − sin²θi)
    t2 = 2 * c * a
    rs = (a2b2 + c2 - t2) / (a2b2 + c2 + t2)
    t3, t4 = a2b2 * c2 + s2 * s2, t2 * s2
    rp = rs * (t3 - t4) / (t3 + t4)
    return 0.5 * (rs + rp)


def dielectric_fresnel(cos_i, eta):
    """Mitsuba's fresnel(cos θi, η): (F, cos θt, η_it, η_ti) for a relative index η = η_int/η_ext,
    cos θi < 0 meaning incidence from inside; F = 1 under total internal reflection."""
    cos_i = np.asarray(cos_i, dtype=np.float64)
    outside = cos_i >= 0
    eta_it = np.where(outside, eta, 1 / eta)
    eta_ti = 1 / eta_it
    cos_t2 = 1 - (1 - cos_i * cos_i) * eta_ti * eta_ti
    ci, ct = np.abs(cos_i), np.sqrt(np.maximum(cos_t2, 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        a_s = (ci - eta_it * ct) / (ci + eta_it * ct)
        a_p = (ct - eta_it * ci) / (ct + eta_it * ci)
    r = 0.5 * (a_s ** 2 + a_p ** 2)
    r = np.where(eta == 1, 0.0, np.where(ci == 0, 1.0, r))
    return r, np.where(outside, -ct, ct), eta_it, eta_ti


# --- BSDFs -----------------------------------------------------------------------------------

Fresnel = Callable[[np.ndarray], np.ndarray]        # cos θ (...) -> F (..., channels)


def constant_fresnel(F) -> Fresnel:
    F = np.atleast_1d(np.asarray(F, dtype=np.float64))
    return lambda c: np.broadcast_to(F, np.shape(c) + F.shape)


def conductor(eta=(0.0, 0.0, 0.0), k=(1.0, 1.0, 1.0), specular_reflectance=(1.0, 1.0, 1.0)) -> Fresnel:
    """Mitsuba's roughconductor Fresnel: the exact term of η + iκ times specular_reflectance.
    Its defaults (η = 0, κ = 1) are a perfect mirror, F = 1."""
    s = np.asarray(specular_reflectance, dtype=np.float64)
    return lambda c: conductor_fresnel(c, eta, k) * s


@dataclass(frozen=True)
class RoughConductor:
    microfacet: Microfacet
    fresnel: Fresnel = conductor()

    def eval(self, wi, wo):
        """f·cos θo: F(ωi·m) D(m) G2 / (4 cos θi), m the half vector; 0 unless both above."""
        m = _unit(wi + wo)
        md = self.microfacet
        value = md.D(m) * md.G(wi, wo, m) / (4 * wi[..., 2])
        value = np.where((wi[..., 2] > 0) & (wo[..., 2] > 0), value, 0.0)
        return value[..., None] * self.fresnel(np.maximum(_dot(wi, m), 0.0))


@dataclass(frozen=True)
class RoughDielectric:
    """Mitsuba's roughdielectric with η = int_ior/ext_ior; ωi below the surface means inside."""
    microfacet: Microfacet
    eta: float = 1.5046 / 1.000277            # Mitsuba's defaults: bk7 in air
    specular_reflectance: float = 1.0
    specular_transmittance: float = 1.0

    def eval(self, wi, wo, mode: str = "radiance"):
        """f·|cos θo| (one channel). Transmission carries Mitsuba's 1/η² in radiance mode
        (solid angle compression); mode = "importance" leaves it out."""
        ci, co = wi[..., 2], wo[..., 2]
        reflect = ci * co > 0
        eta = np.where(ci > 0, self.eta, 1 / self.eta)
        m = _unit(wi + wo * np.where(reflect, 1.0, eta)[..., None])
        m = m * np.where(m[..., 2] < 0, -1.0, 1.0)[..., None]
        md = self.microfacet
        D, G = md.D(m), md.G(wi, wo, m)
        F = dielectric_fresnel(_dot(wi, m), self.eta)[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            r = self.specular_reflectance * F * D * G / (4 * np.abs(ci))
            scale = 1 / eta ** 2 if mode == "radiance" else 1.0
            dm, om = _dot(wi, m), _dot(wo, m)
            t = self.specular_transmittance * np.abs(scale * (1 - F) * D * G * eta * eta * dm * om
                                                     / (ci * (dm + eta * om) ** 2))
        return np.where(ci == 0, 0.0, np.where(reflect, r, t))[..., None]
