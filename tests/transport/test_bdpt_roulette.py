"""BDPT at unbounded depth (bdpt.cl, docs/theory.md §9): Russian roulette on both subpaths, the
light subpath stored up to a cap, and MIS weights that sum to 1 over the strategies that exist.
The suite checks the default caps (2 where every surface is diffuse, else 8) against every
unbounded truth; here a cap of 1 to 3 light vertices (most long paths have strategies beyond it)
must keep the furnace unbiased, and the same kernel with the weights not renormalised must fail,
at the same seed."""
import json
import subprocess
import sys

import pytest

from harness.images.stats import compare_to_truth
from harness.transport.launch import render_sums
from harness.transport.run import image_truth
from harness.transport.scene_files import builtin_scenes, resolve_scene
from harness.transport.source import DIFFUSE_LIGHT_CAP, TransportSpec, kernel_spec, light_cap, light_vertices

ALPHA = 0.01            # family-wise over the caps (Bonferroni)
CAPS = (1, 2, 3)


def _whole_image_p(device, scene, spec, truth):
    r = render_sums(device, scene, spec, 64, 20261225, 3)
    return compare_to_truth(r.moments(), truth.mean, truth.error, 2.0 ** -22).image_p_value


def test_small_light_caps_keep_the_furnace_unbiased_and_the_unrenormalised_twin_fails(device):
    scene = resolve_scene("furnace")
    truth = image_truth(scene)
    for cap in CAPS:
        p = _whole_image_p(device, scene, TransportSpec("bdpt", "balance", -1, light_cap=cap), truth)
        assert p > ALPHA / len(CAPS), (cap, p)
    twin = TransportSpec("bdpt", "balance", -1, defect="bdpt_cap_not_renormalised", light_cap=2)
    assert _whole_image_p(device, scene, twin, truth) < 1e-6


def test_the_light_subpath_stops_early_only_where_every_surface_is_diffuse():
    """Diffuse scenes (a point light's too: s = 1 reaches it from every camera vertex) take the
    short light subpath; a specular chain, glossy transmission or a medium keeps abi.h's cap for
    its caustics; a bounded depth keeps every light vertex; a cap asked for is kept."""
    spec = TransportSpec("bdpt")
    caps = {name: light_cap(resolve_scene(name), spec) for name in
            ("cornell-box", "cornell-box-mesh", "spectral-cornell-box", "point-in-sphere", "furnace",
             "caustic", "mirror", "rough-glass", "rough-sphere", "fog-box", "spectral-caustic")}
    assert caps == {"cornell-box": 2, "cornell-box-mesh": 2, "spectral-cornell-box": 2, "point-in-sphere": 2,
                    "furnace": 2, "caustic": 0, "mirror": 0, "rough-glass": 0, "rough-sphere": 0, "fog-box": 0,
                    "spectral-caustic": 0}, caps
    cornell = resolve_scene("cornell-box")
    assert light_cap(cornell, TransportSpec("bdpt", max_depth=5)) == 0
    assert light_cap(cornell, TransportSpec("bdpt", light_cap=5)) == 5
    assert light_cap(cornell, TransportSpec("path_nee")) == 0
    assert ("BDPT_LIGHT_CAP", str(DIFFUSE_LIGHT_CAP)) in kernel_spec(cornell, spec).defines
    assert not any(k == "BDPT_LIGHT_CAP" for k, _ in kernel_spec(resolve_scene("caustic"), spec).defines)
    # what the case's record says the kernel stores (bdpt.cl's NL)
    assert [light_vertices(cornell, spec), light_vertices(resolve_scene("caustic"), spec),
            light_vertices(cornell, TransportSpec("bdpt", max_depth=5)),
            light_vertices(cornell, TransportSpec("bdpt", max_depth=12))] == [2, 8, 5, 8]


def test_render_bdpt_needs_no_max_depth(tmp_path):
    out = tmp_path / "r.json"
    r = subprocess.run([sys.executable, "-m", "harness", "render", "furnace", "--method", "bdpt", "--spp", "4",
                        "--json", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    d = json.loads(out.read_text())
    assert d["max_depth"] == -1 and d["light_vertices"] == DIFFUSE_LIGHT_CAP     # the furnace is all diffuse


@pytest.mark.slow       # a kernel per scene
def test_bdpt_renders_every_scene_it_can_see_at_unbounded_depth(device):
    from harness.transport.render import render
    names = [n for n in builtin_scenes() if "bdpt" in resolve_scene(n).methods()]
    assert len(names) >= 15, names
    for name in names:
        out = render(name, method="bdpt", mis="power", spp=2, seed=1, max_depth=-1, exr=None, png=None,
                     json_path=None, device=device)
        assert out["capped"] == 0 and out["non_finite"] == 0 and min(out["image_mean"]) > 0, (name, out["capped"])
