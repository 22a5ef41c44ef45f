"""Helpers shared by tests of several rooms."""
import os
import subprocess
import sys

import numpy as np


def cli(*args, env=None, cwd=None):
    """`python -m harness ARGS` in a subprocess, as a user runs it."""
    e = {**os.environ, **(env or {})}
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True, env=e, cwd=cwd)


def chunk_records(x, chunk, shift):
    """The records moments.h writes for values x in chunks of `chunk`, made in NumPy."""
    d = x.reshape(-1, chunk) - shift
    return np.stack([np.full(d.shape[0], chunk, float), d.sum(1), (d ** 2).sum(1), (d ** 3).sum(1),
                     (d ** 4).sum(1), d.min(1), d.max(1), np.zeros(d.shape[0])], axis=1)


def variance_with_se(x):
    """The sample variance of x and its standard error, √((m4 − m2²)/n) from the sample's own
    central moments (no normality assumed)."""
    x = np.asarray(x, dtype=float)
    d = x - x.mean()
    m2, m4 = np.mean(d ** 2), np.mean(d ** 4)
    return float(x.var(ddof=1)), float(np.sqrt((m4 - m2 * m2) / x.size))


# The check that must catch each broken twin (a twin failed by another check only would pass by
# luck): by its defect, or by id where the twin has none. Integrals and walks
# (harness/estimators/abi.py): the variance defects leave the mean right; every other one moves it.
CAUGHT_BY = {"shared_sample": "variance", "independent_control": "variance",
             "overlapping_strata": "bias", "no_pdf_division": "bias", "weights_above_one": "bias",
             "no_survival_division": "bias", "scaled": "bias", "source_twice": "bias", "skips_last_vertex": "bias",
             "broken-walk-truncated": "solution", "broken-kernel-wrong-mean": "bias",
             # transport (harness/transport/abi.py): "image" where the whole image's mean moves,
             # "blocks" where only some pixels do, "agreement" against a reference render
             "nee_no_light_cosine": "image", "mis_double_count": "image", "rr_no_division": "image",
             "lossy_mirror": "image", "pixel_offset": "blocks", "light_no_cos3": "blocks",
             "bdpt_camera_weights_only": "image", "bdpt_no_visibility": "agreement", "free_flight_pdf": "image",
             "light_medium_no_transmittance": "image", "cmf_no_normalisation": "image", "hero_pdf": "image",
             "dispersion_keeps_secondaries": "image", "microfacet_height_correlated_g": "image",
             "rough_jacobian": "agreement", "rough_fresnel_side": "agreement", "bvh_skips_far_child": "image",
             "bvh_split_off_by_one": "image", "triangle_winding": "image",
             "generic_light_count": "image", "mis_area_measure": "image", "point_light_no_transmittance": "agreement",
             "bdpt_rr_no_division": "image", "bdpt_cap_not_renormalised": "image",
             "bdpt_medium_no_transmittance": "image", "bdpt_dispersion_no_balance": "image",
             "broken-truncation-unmarked": "solution"}


def catching_check(case_id, defect):
    """The check named for a broken twin (CAUGHT_BY)."""
    return CAUGHT_BY[defect or case_id]

# the skip reason of every test that needs Mitsuba (an optional extra)
MITSUBA_OPTIONAL = "Mitsuba 3 is optional: pip install 'mc-harness[mitsuba]'"
