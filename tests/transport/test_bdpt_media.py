"""BDPT in participating media (bdpt.cl, docs/theory.md §9): free flights on both subpaths,
medium vertices scattered and connected by the phase function, connections through the
transmittance, MIS in the volumetric measure. Each render must meet its scene's truth (the
scattering furnace with the camera in the medium and in a clear bubble, the absorbing slab,
by the generic kernel too) and agree with path_nee in the fog; the twin whose connections forget
the transmittance must fail. Each test is at α = 1e-3 per render; the twins must reach 1e-6."""
import pytest

from harness.images.stats import compare_renders, compare_to_truth
from harness.transport.launch import render_sums
from harness.transport.scene_files import resolve_scene
from harness.transport.source import TransportSpec
from harness.transport.truth import derive_image_truth

ALPHA = 1e-3
REL = 2.0 ** -22            # float rounding allowance of the comparisons


def _sums(device, name, spec, spp, seed):
    r = render_sums(device, resolve_scene(name), spec, spp, seed, 11)
    assert r.non_finite == 0 and r.capped == 0, name
    return r


def test_bdpt_in_media_meets_the_truths(device):
    for name, spec, spp in (("medium-furnace", TransportSpec("bdpt", "power"), 128),
                            ("medium-furnace-bubble", TransportSpec("bdpt", "balance"), 128),
                            ("absorbing-slab", TransportSpec("bdpt", "power"), 128),
                            ("absorbing-slab", TransportSpec("bdpt", "power", generic=True), 64)):
        truth = derive_image_truth(resolve_scene(name))
        t = compare_to_truth(_sums(device, name, spec, spp, 5).moments(), truth.mean, truth.error, REL)
        assert t.p_value > ALPHA and t.image_p_value > ALPHA, (name, spec.generic, t.summary())


def test_bdpt_connections_without_transmittance_fail(device):
    truth = derive_image_truth(resolve_scene("medium-furnace-bubble"))
    r = _sums(device, "medium-furnace-bubble", TransportSpec("bdpt", "power", defect="bdpt_medium_no_transmittance"),
              128, 5)
    assert compare_to_truth(r.moments(), truth.mean, truth.error, REL).image_p_value < 1e-6


@pytest.mark.slow           # two kernels on the fog, about 30 s
def test_bdpt_in_the_fog_agrees_with_path_nee(device):
    nee = _sums(device, "fog-box", TransportSpec("path_nee", "power"), 1024, 3).moments()
    t = compare_renders(_sums(device, "fog-box", TransportSpec("bdpt", "power"), 512, 4).moments(), nee, "path_nee",
                        REL)
    assert t.p_value > ALPHA and t.image_p_value > ALPHA, t.summary()
