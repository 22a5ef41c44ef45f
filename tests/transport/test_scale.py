"""Scenes float32 cannot hold are refused in one line (harness/transport/scale.py); scenes just
inside its limits render their truth: the furnace's Le/(1 − ρ) does not depend on its size."""
from __future__ import annotations

import pytest

from harness import session
from harness.core.errors import CaseError
from harness.transport import scale, scene_files
from harness.transport.scene_files import SCENES_DIR, load_scene
from tests.helpers import cli

FURNACE = (SCENES_DIR / "furnace.toml").read_text()


def scaled_furnace(k: float, translate: float = 0.0) -> str:
    """The furnace scaled by k about the origin (camera and sphere), then moved by translate along x."""
    x = lambda v: v * k + translate
    s = FURNACE.replace("origin = [0.3, -0.2, 0.1]", f"origin = [{x(0.3)!r}, {-0.2 * k!r}, {0.1 * k!r}]")
    s = s.replace("target = [0.3, -0.2, 1.1]", f"target = [{x(0.3)!r}, {-0.2 * k!r}, {1.1 * k!r}]")
    steps = ([f"{{ translate = [{translate!r}, 0, 0] }}"] if translate else []) + [f"{{ scale = {k!r} }}"]
    return s.replace("radius = 1\n", f"radius = 1\nto_world = [{', '.join(steps)}]\n")


def _run(tmp_path, device, scenes: dict[str, str], methods=("path_nee",)) -> dict:
    cases = []
    for name, text in scenes.items():
        (tmp_path / f"{name}.toml").write_text(text)
        for m in methods:
            extra = 'max_depth = 5\nexpect = "biased"\n' if m == "bdpt" else ""
            cases.append(f'[[case]]\nid = "{name}-{m}"\nestimator = "transport"\nscene = "{name}.toml"\n'
                         f'method = "{m}"\nspp = 256\n{extra}')
    (tmp_path / "cases.toml").write_text("\n".join(cases))
    return session.run([str(tmp_path / "cases.toml")], device=device)


INSIDE = {"up": scaled_furnace(5e16), "down": scaled_furnace(2e-17)}


def test_furnaces_just_inside_the_limits_render_their_truth(tmp_path, device):
    # 5e16 and 2e-17: within a factor 2 of MAX_LENGTH and MIN_LENGTH; the checks at α = 0.01 (Holm)
    r = _run(tmp_path, device, INSIDE)
    assert r["summary"]["failed"] == 0, [c["id"] for c in r["cases"] if c["verdict"] != "pass"]


@pytest.mark.slow
def test_every_method_just_inside_the_limits(tmp_path, device):
    r = _run(tmp_path, device, INSIDE, methods=("path", "light", "bdpt"))
    assert r["summary"]["failed"] == 0, [c["id"] for c in r["cases"] if c["verdict"] != "pass"]


def test_the_check_is_what_keeps_an_overflowing_scene_out(tmp_path, device, monkeypatch):
    # the twin: without the check, the furnace at 1e20 (r² = 1e40 overflows float32) is rendered
    # and its render is wrong, which the same run catches
    monkeypatch.setattr(scene_files, "check_scale", lambda *a: None)
    r = _run(tmp_path, device, {"over": scaled_furnace(1e20)})
    assert r["summary"]["failed"] == 1


SPHERE = "[[shape]]\ntype = \"sphere\"\ncenter = {c}\nradius = {r}\nbsdf = {{ type = \"diffuse\", reflectance = 0.5 }}\n"
BUBBLE = ("[[shape]]\ntype = \"cube\"\nto_world = [{{ translate = [0.3, -0.2, 0.6] }}, {{ scale = {r} }}]\n"
          "bsdf = {{ type = \"null\" }}\nmedium = {{ sigma_a = 0, sigma_s = 1 }}\n")
TRIANGLE = ("[[shape]]\ntype = \"triangles\"\nvertices = [[1, 0, 0], [0, 1, 0], {v}]\nindices = [[0, 1, 2]]\n"
            "bsdf = {{ type = \"diffuse\", reflectance = 0.5 }}\n")
POINT = "[[emitter]]\ntype = \"point\"\nposition = [{p}, 0, 0]\nintensity = 1\n"


@pytest.mark.parametrize("text, where", [
    (FURNACE.replace("radius = 1\n", "radius = 1e30\n"), "shape #1 (sphere), field 'radius'"),   # the issue's
    (scaled_furnace(2e17), "shape #1 (sphere), field 'to_world'"),
    (scaled_furnace(5e-18), "shape #1 (sphere), field 'to_world'"),
    (scaled_furnace(1, translate=2e17), "camera, field 'origin'"),
    (FURNACE + POINT.format(p=2e17), "emitter #1, field 'position'"),
    (scaled_furnace(1, translate=1e5), "shape #1 (sphere), field 'to_world'"),    # 1 across at 1e5: 7 digits
    (FURNACE + SPHERE.format(c="[0.3, -0.2, 0.6]", r=1e-3), "shape #2 (sphere), field 'radius'"),  # b² − c
    (FURNACE + BUBBLE.format(r=5e-4), "shape #2 (cube), field 'to_world'"),        # NULL_EDGE_STEP
    (FURNACE + SPHERE.format(c="[2e17, 0, 0]", r=1), "shape #2 (sphere), field 'center'"),
    (FURNACE + TRIANGLE.format(v="[2e17, 0, 0]"), "shape #2 (triangles), field 'vertices'"),
    (FURNACE + TRIANGLE.format(v="[0, 1e-18, 0]").replace("[1, 0, 0], [0, 1, 0]", "[1e-18, 0, 0], [0, 0, 0]"),
     "shape #2 (triangles), field 'vertices'"),
], ids=["radius-1e30", "scale-2e17", "scale-5e-18", "camera-far", "point-light-far", "far-from-origin",
        "small-sphere", "null-bubble", "sphere-far", "triangle-far", "triangle-tiny"])
def test_just_outside_the_limits_is_refused(tmp_path, text, where):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    with pytest.raises(CaseError) as e:
        load_scene(path)
    assert str(e.value).startswith(f"{path}: {where}"), e.value


def test_inside_the_relative_limits_loads(tmp_path):
    # the same shapes a factor 2 or more inside: the furnace (1 across) 5e3 from the origin (refused
    # beyond 1/6e-5 ≈ 1.7e4), a sphere of radius 0.015 in a scene 3.46 across (refused below
    # 6.9e-3), a null cube of half-side 2e-3 (refused below 1e-3), and the whole furnace at 1e-6
    # (no singular to_world: that test is relative)
    for text in (scaled_furnace(1, translate=5e3),
                 FURNACE + SPHERE.format(c="[0.3, -0.2, 0.6]", r=0.015),
                 FURNACE + BUBBLE.format(r=2e-3),
                 scaled_furnace(1e-6)):
        (tmp_path / "s.toml").write_text(text)
        load_scene(tmp_path / "s.toml")      # raises if refused


def test_the_cli_refuses_the_issues_sphere_in_one_line(tmp_path):
    (tmp_path / "big.toml").write_text(FURNACE.replace("radius = 1\n", "radius = 1e30\n"))
    p = cli("render", str(tmp_path / "big.toml"), "--spp", "1")
    assert p.returncode == 2 and p.stdout == "", p.stdout
    assert len(p.stderr.splitlines()) == 1 and "field 'radius'" in p.stderr and "scale the whole scene" in p.stderr
