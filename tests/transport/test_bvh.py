"""The host-built BVH (harness/transport/bvh.py): the tree is valid in the kernels' layout, its ray
cast equals brute force ray for ray, its SAH cost beats a median split, and its broken twin is
caught by the same comparison."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from harness.transport.bvh import MAX_DEPTH, build_bvh, cast_bvh, moller_trumbore, triangle_bounds, tree_depth


def random_triangles(n: int, seed: int, size: float = 0.05) -> np.ndarray:
    """(n, 3, 3) triangles scattered in the unit cube."""
    rng = np.random.default_rng(seed)
    c = rng.random((n, 1, 3))
    return c + size * rng.standard_normal((n, 3, 3))


def icosphere(subdivisions: int) -> np.ndarray:
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return s.vertices[s.faces]


def bounds(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return triangle_bounds(tri[:, 0], tri[:, 1], tri[:, 2])


def check_tree(bvh, lo: np.ndarray, hi: np.ndarray, leaf_cap: int) -> None:
    """Every item in exactly one leaf, boxes nested and holding their triangles in float32,
    depth-first order, word 7 of an interior node -(axis + 1), the first child on the low side."""
    nodes, words = bvh.nodes, bvh.nodes.view(np.int32)
    M, F = len(nodes), len(lo)
    assert nodes.dtype == np.float32 and nodes.shape == (M, 8)
    assert bvh.order.dtype == np.int64 and np.array_equal(np.sort(bvh.order), np.arange(F))
    cen = 0.5 * (lo + hi)
    seen, visits = np.zeros(F, int), np.zeros(M, int)
    box64 = nodes[:, :6].astype(np.float64)

    def walk(i: int, parent: int, next_index: int) -> tuple[int, int, int]:
        """Checks the subtree at i; returns its item range and the index after it (depth first)."""
        assert i == next_index, f"node {i} is not where depth-first order puts it ({next_index})"
        visits[i] += 1
        if parent >= 0:
            assert (box64[i, :3] >= box64[parent, :3]).all() and (box64[i, 3:] <= box64[parent, 3:]).all()
        if words[i, 7] > 0:
            start, count = int(words[i, 6]), int(words[i, 7])
            assert count <= leaf_cap
            items = bvh.order[start:start + count]
            seen[start:start + count] += 1
            assert (lo[items] >= box64[i, :3]).all() and (hi[items] <= box64[i, 3:]).all()
            return start, start + count, i + 1
        axis = -int(words[i, 7]) - 1
        assert axis in (0, 1, 2)
        a0, a1, after = walk(i + 1, i, i + 1)
        assert int(words[i, 6]) == after, "the second child follows the first child's subtree"
        b0, b1, end = walk(after, i, after)
        assert a1 == b0, "a node's items are contiguous in leaf order"
        low, high = cen[bvh.order[a0:a1], axis], cen[bvh.order[b0:b1], axis]
        assert low.max() <= high.min(), "the first child holds the lower centroids"
        return a0, b1, end

    _, _, end = walk(0, -1, 0)
    assert end == M and (visits == 1).all() and (seen == 1).all()


def leaf_order(bvh, tri: np.ndarray):
    t = tri[bvh.order]
    return t[:, 0], t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]


def brute_force(v0, e1, e2, o, d) -> tuple[np.ndarray, np.ndarray]:
    """Every ray against every triangle: the least t, ties to the lowest index."""
    R, F = len(o), len(v0)
    best_t, best_k = np.full(R, np.inf), np.full(R, -1, np.int64)
    block = max(1, (1 << 20) // R)
    for k0 in range(0, F, block):
        k = np.arange(k0, min(F, k0 + block))
        pk, pr = np.repeat(k, R), np.tile(np.arange(R), len(k))
        t = moller_trumbore(v0[pk], e1[pk], e2[pk], o[pr], d[pr]).reshape(len(k), R)
        j = np.argmin(t, axis=0)
        tj = t[j, np.arange(R)]
        better = tj < best_t
        best_t[better], best_k[better] = tj[better], k[j[better]]
    return best_t, best_k


def rays_into_cube(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.random((n, 3)) * 1.4 - 0.2, rng.standard_normal((n, 3))


def rays_at_sphere(n: int, seed: int, inside: bool) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    if inside:
        return 0.3 * rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    o = rng.standard_normal((n, 3))
    o *= 3 / np.linalg.norm(o, axis=1, keepdims=True)
    return o, -o + 0.8 * rng.standard_normal((n, 3))      # mostly toward the sphere, some past it


# ------------------------------------------------------------------ the tree

@pytest.mark.parametrize("tri", [random_triangles(3000, 1), icosphere(3), random_triangles(5, 2)],
                         ids=["random", "icosphere", "five"])
def test_tree_is_valid(tri):
    lo, hi = bounds(tri)
    bvh = build_bvh(lo, hi)
    check_tree(bvh, lo, hi, leaf_cap=16)
    assert bvh.depth == tree_depth(bvh.nodes)


def test_one_triangle_is_one_leaf():
    lo, hi = bounds(random_triangles(1, 3))
    bvh = build_bvh(lo, hi)
    assert bvh.nodes.shape == (1, 8)
    assert bvh.nodes.view(np.int32)[0, 6:].tolist() == [0, 1]
    assert bvh.sah_cost == 1.0 and bvh.depth == 0


def test_equal_centroids_are_halved_by_index():
    """A stack of one triangle repeated: no split separates them, so leaves of up to 4 * leaf_size."""
    tri = np.repeat(random_triangles(1, 4), 100, axis=0)
    lo, hi = bounds(tri)
    bvh = build_bvh(lo, hi, leaf_size=2)
    check_tree(bvh, lo, hi, leaf_cap=8)
    counts = bvh.nodes.view(np.int32)[:, 7]
    assert counts[counts > 0].max() > 2      # leaves larger than leaf_size: splitting gains nothing


def test_centroids_spread_by_denormals_only():
    """bins / spread overflows: no split is found, so the node is halved by index, not looped on."""
    tri = np.repeat(random_triangles(1, 26), 100, axis=0)
    tri[:, :, 0] = np.arange(100)[:, None] * 5e-324        # x: 0 to 99 of the least denormal
    assert np.isinf(16 / (99 * 5e-324))                     # the premise
    lo, hi = bounds(tri)
    check_tree(build_bvh(lo, hi), lo, hi, leaf_cap=16)


def test_float32_boxes_are_rounded_outward():
    """0.1 and 0.7 round up and down in float32: the box must still contain the float64 bounds."""
    lo = np.array([[0.1, 0.1, 0.1], [0.3, 0.3, 0.3]])
    hi = np.array([[0.7, 0.7, 0.7], [1 / 3, 1 / 3, 1 / 3]])
    assert float(np.float32(0.1)) > 0.1 and float(np.float32(0.7)) < 0.7     # the premise
    box = build_bvh(lo, hi).nodes[0, :6].astype(np.float64)
    assert (box[:3] <= lo.min(axis=0)).all() and (box[3:] >= hi.max(axis=0)).all()
    assert (box[:3] > lo.min(axis=0) - 1e-7).all()              # one float32 step, not more


def test_deterministic():
    lo, hi = bounds(random_triangles(5000, 5))
    a, b = build_bvh(lo, hi), build_bvh(lo, hi)
    assert a.nodes.tobytes() == b.nodes.tobytes() and np.array_equal(a.order, b.order)
    assert a.sah_cost == b.sah_cost


def test_sah_beats_a_median_split():
    """Where SAH matters, a small dense object in a large scene, its cost is well below the median
    tree's (measured: an icosphere on a ground plane 4.9 against 12.8; a cluster in a sparse room
    16.5 against 28.7); on a lone icosphere the margin is small (33.4 against 38.5)."""
    ball = icosphere(4) * 0.05 + [5, 5, 0.05]
    ground = np.array([[[0, 0, 0], [10, 0, 0], [10, 10, 0]], [[0, 0, 0], [10, 10, 0], [0, 10, 0]]], float)
    cluster = 0.5 + 0.02 * random_triangles(4000, 7, size=0.01)
    room = random_triangles(400, 8, size=0.002) * 10
    for tri, ratio in ((np.concatenate([ball, ground]), 0.5), (np.concatenate([cluster, room]), 0.7),
                       (icosphere(4), 0.95)):
        lo, hi = bounds(tri)
        sah, median = build_bvh(lo, hi).sah_cost, build_bvh(lo, hi, split="median").sah_cost
        assert sah < ratio * median, (sah, median)


def test_median_tree_is_valid():
    tri = random_triangles(2000, 9)
    lo, hi = bounds(tri)
    check_tree(build_bvh(lo, hi, split="median"), lo, hi, leaf_cap=4)


# ------------------------------------------------------------------ the ray cast

def test_moller_trumbore_on_a_known_triangle():
    """The triangle (0,0,0), (1,0,0), (0,1,0) in z = 0, rays down from z = 2 (and up from z = -2:
    no culling of either side); edges and corners count, outside and behind do not."""
    x = np.array([[0.25, 0.25], [0.0, 0.5], [0.5, 0.5], [0.0, 0.0], [0.6, 0.6], [-0.01, 0.5], [0.3, 0.3]])
    n = len(x)
    v0, e1, e2 = np.zeros((n, 3)), np.tile([1.0, 0, 0], (n, 1)), np.tile([0, 1.0, 0], (n, 1))
    for z, dz in ((2.0, -0.5), (-2.0, 1.0)):
        o = np.column_stack([x, np.full(n, z)])
        d = np.tile([0, 0, dz], (n, 1)).astype(float)
        d[-1] = [0, 0, -dz]                                    # pointing away: t < 0
        t = moller_trumbore(v0, e1, e2, o, d)
        expected = abs(z / dz)
        assert t.tolist() == [expected] * 4 + [np.inf] * 3
    parallel = moller_trumbore(v0[:1], e1[:1], e2[:1], np.array([[0.2, 0.2, 0.0]]), np.array([[1.0, 0, 0]]))
    assert parallel[0] == np.inf


@pytest.mark.parametrize("scene", ["random", "icosphere inside", "icosphere outside"])
def test_cast_equals_brute_force(scene):
    if scene == "random":
        tri, (o, d) = random_triangles(2000, 10), rays_into_cube(3000, 11)
    else:
        tri, (o, d) = icosphere(3), rays_at_sphere(3000, 12, inside=scene.endswith("inside"))
    lo, hi = bounds(tri)
    bvh = build_bvh(lo, hi)
    v0, e1, e2 = leaf_order(bvh, tri)
    t, k = cast_bvh(bvh, v0, e1, e2, o, d)
    bt, bk = brute_force(v0, e1, e2, o, d)
    hits = np.isfinite(bt).mean()
    assert 0.2 < hits and (hits > 0.95 if scene == "icosphere inside" else True)
    assert np.array_equal(t, bt) and np.array_equal(k, bk)
    assert t.dtype == np.float64 and k.dtype == np.int64 and ((k == -1) == np.isinf(t)).all()


def test_cast_with_axis_aligned_rays_and_flat_boxes():
    """Rays with zero direction components, onto triangles lying in the planes of their boxes."""
    grid = np.stack(np.meshgrid(np.arange(8.0), np.arange(8.0)), -1).reshape(-1, 1, 2)
    quad = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    xy = (grid + quad[:, None]).reshape(-1, 3, 2)                # 128 triangles tiling z = 0
    tri = np.concatenate([xy, np.zeros((len(xy), 3, 1))], axis=2)
    lo, hi = bounds(tri)
    bvh = build_bvh(lo, hi, leaf_size=1)
    v0, e1, e2 = leaf_order(bvh, tri)
    rng = np.random.default_rng(13)
    o = np.column_stack([rng.random((500, 2)) * 8, np.full(500, 1.0)])
    o[:100, :2] = np.round(o[:100, :2])                          # on shared edges and corners
    d = np.tile([0.0, 0.0, -1.0], (500, 1))
    t, k = cast_bvh(bvh, v0, e1, e2, o, d)
    bt, bk = brute_force(v0, e1, e2, o, d)
    inside = (o[:, :2] <= 8).all(axis=1)
    assert (t[inside] == 1.0).all() and np.array_equal(k, bk) and np.array_equal(t, bt)


def test_no_rays_and_no_hits():
    tri = random_triangles(50, 14)
    lo, hi = bounds(tri)
    bvh = build_bvh(lo, hi)
    v0, e1, e2 = leaf_order(bvh, tri)
    t, k = cast_bvh(bvh, v0, e1, e2, np.zeros((0, 3)), np.zeros((0, 3)))
    assert t.shape == (0,) and k.shape == (0,)
    t, k = cast_bvh(bvh, v0, e1, e2, np.full((3, 3), 5.0), np.tile([1.0, 0, 0], (3, 1)))
    assert np.isinf(t).all() and (k == -1).all()


def test_broken_twin_is_caught():
    """defect="split_off_by_one": left children's boxes leave out their split bin, so rays miss
    triangles; the brute-force comparison sees it (and the tree check does too)."""
    tri, (o, d) = random_triangles(2000, 10), rays_into_cube(3000, 11)
    lo, hi = bounds(tri)
    bvh = build_bvh(lo, hi, defect="split_off_by_one")
    v0, e1, e2 = leaf_order(bvh, tri)
    t, k = cast_bvh(bvh, v0, e1, e2, o, d)
    bt, bk = brute_force(v0, e1, e2, o, d)
    wrong = (k != bk).sum()
    assert wrong > 30, wrong                           # measured: 100 of 3000 rays (1242 hit)
    with pytest.raises(AssertionError):
        check_tree(bvh, lo, hi, leaf_cap=16)


def test_bad_arguments():
    lo, hi = bounds(random_triangles(10, 15))
    for kwargs in ({"leaf_size": 0}, {"bins": 1}, {"defect": "nope"}, {"split": "nope"}):
        with pytest.raises(ValueError):
            build_bvh(lo, hi, **kwargs)
    with pytest.raises(ValueError):
        build_bvh(lo[:, :2], hi[:, :2])
    with pytest.raises(ValueError):
        build_bvh(np.zeros((0, 3)), np.zeros((0, 3)))
    bad = lo.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError):
        build_bvh(bad, hi)


@pytest.mark.slow
def test_large_scene_equals_brute_force_on_a_sample():
    """10^5 triangles, 20,000 rays: the fast tests' scenes, larger (deeper trees, chunked binning)."""
    tri = random_triangles(100_000, 16, size=0.004)
    lo, hi = bounds(tri)
    bvh = build_bvh(lo, hi)
    check_tree(bvh, lo, hi, leaf_cap=16)
    v0, e1, e2 = leaf_order(bvh, tri)
    o, d = rays_into_cube(2000, 17)
    t, k = cast_bvh(bvh, v0, e1, e2, o, d)
    bt, bk = brute_force(v0, e1, e2, o, d)
    assert np.array_equal(t, bt) and np.array_equal(k, bk)


def test_cast_checks_its_arguments():
    tri = random_triangles(20, 18)
    lo, hi = bounds(tri)
    bvh = build_bvh(lo, hi)
    v0, e1, e2 = leaf_order(bvh, tri)
    o, d = rays_into_cube(5, 19)
    with pytest.raises(ValueError, match="leaf order"):
        cast_bvh(bvh, v0[:-1], e1[:-1], e2[:-1], o, d)
    with pytest.raises(ValueError, match="leaf order"):
        cast_bvh(bvh, v0, e1, e2, o, d[:, :2])


@pytest.mark.parametrize("leaf_size, bins", [(1, 2), (2, 3), (8, 32)])
def test_other_leaf_sizes_and_bin_counts(leaf_size, bins):
    tri = random_triangles(3000, 21)
    lo, hi = bounds(tri)
    check_tree(build_bvh(lo, hi, leaf_size=leaf_size, bins=bins), lo, hi, leaf_cap=4 * leaf_size)


def test_ties_go_to_the_lowest_index():
    """Two stacks of identical triangles (500 and 700 deep): every hit is a tie of hundreds, and
    the ray cast must report the lowest leaf-order index among them, as brute force does."""
    stacks = [np.repeat(random_triangles(1, s), n, axis=0) for s, n in ((23, 500), (24, 700))]
    tri = np.concatenate(stacks)
    lo, hi = bounds(tri)
    bvh = build_bvh(lo, hi)
    check_tree(bvh, lo, hi, leaf_cap=16)
    v0, e1, e2 = leaf_order(bvh, tri)
    rng = np.random.default_rng(25)
    targets = np.concatenate([s[0].mean(axis=0) + 0.01 * rng.standard_normal((100, 3)) for s in stacks])
    o = targets + rng.standard_normal((200, 3))
    t, k = cast_bvh(bvh, v0, e1, e2, o, targets - o)
    bt, bk = brute_force(v0, e1, e2, o, targets - o)
    assert np.isfinite(t).sum() > 50
    assert np.array_equal(t, bt) and np.array_equal(k, bk)


def test_depth_is_bounded():
    """Tiny triangles at x = 2^k: binned SAH peels a few off per level (depth 112 without the
    bound); near MAX_DEPTH the builder halves by index instead, so kernels can size their stacks."""
    k = np.arange(400.0)
    base = np.array([[1, 0, 0], [1.01, 0.01, 0], [1.01, 0, 0.01]])
    tri = (2.0 ** k)[:, None, None] * base
    lo, hi = bounds(tri)
    bvh = build_bvh(lo, hi)
    assert bvh.depth == MAX_DEPTH
    check_tree(bvh, lo, hi, leaf_cap=16)
    v0, e1, e2 = leaf_order(bvh, tri)
    rng = np.random.default_rng(27)
    targets = tri[rng.integers(0, 120, 300)].mean(axis=1)      # the ones float32 boxes still hold
    o = np.zeros((300, 3)) + [0, 0.001, 0.001]
    t, k_hit = cast_bvh(bvh, v0, e1, e2, o, targets - o)
    bt, bk = brute_force(v0, e1, e2, o, targets - o)
    assert np.isfinite(t).sum() > 100 and np.array_equal(t, bt) and np.array_equal(k_hit, bk)
