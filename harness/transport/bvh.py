"""A bounding volume hierarchy over triangles, built on the host with numpy by binned SAH
(Wald 2007, "On fast construction of SAH-based bounding volume hierarchies"), and a host-side
ray cast through it (the truths' ray cast for meshes; the kernels traverse the same layout).

The build is top-down but works a whole level of the tree at a time: every node of a level is a
contiguous range of `order`, its items are binned by centroid on all three axes at once
(scatter-min/max over (node, axis, bin) keys), the best split of every node is found by prefix
scans, and one stable partition per level moves every item to its child. Only at the end are the
nodes laid out depth first. The cost is a few dozen numpy passes per level, not per node.

A node is a leaf when it holds at most leaf_size items, or when no split beats its leaf cost (SAH
with traversal cost 1 and intersection cost 1 per triangle) and it holds at most 4 * leaf_size;
a larger node is split anyway, by its best binned split (valid whenever its centroids differ:
the extreme centroids fall in the first and last bins), or in halves by index if its centroids
all coincide. A node whose binned split would leave no room for a balanced subtree above
MAX_DEPTH is halved by index too (only for pathological inputs, e.g. exponentially spaced
triangles, where binned SAH peels off a few triangles per level).

Node layout (the kernels' ABI), `nodes` (M, 8) float32, depth-first, root at 0, an interior
node's first child at i + 1:
  words 0-2  the box's min, 3-5 its max: float32 rounded outward from the float64 bounds;
  word 6     (int32 bits) interior: the second child's index; leaf: its first item in leaf order;
  word 7     (int32 bits) interior: -(split axis + 1); leaf: its item count (>= 1).
The first child holds the lower centroids on the split axis: a ray whose direction is positive
on that axis meets it first.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

DEFECTS = ("", "split_off_by_one")
SPLITS = ("sah", "median")
MAX_DEPTH = 64                  # no leaf is deeper (root 0): a depth-first stack of MAX_DEPTH + 1 entries suffices
BIN_SLOTS = 1 << 20             # (node, axis, bin) slots binned at once: bounds the build's memory
INT32_LIMIT = 2**31 - 1


@dataclass(frozen=True, eq=False)
class BVH:
    nodes: np.ndarray     # (M, 8) float32, layout above
    order: np.ndarray     # (F,) int64: leaf-order position k holds input triangle order[k]
    build_seconds: float
    sah_cost: float       # traversal 1, intersection 1 per triangle, relative to the root's area
    depth: int = -1       # the deepest node's depth (root 0); -1: unknown, cast_bvh measures it


def triangle_bounds(v0: np.ndarray, v1: np.ndarray, v2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each triangle's box, the (lo, hi) that build_bvh takes."""
    return np.minimum(np.minimum(v0, v1), v2), np.maximum(np.maximum(v0, v1), v2)


def build_bvh(lo: np.ndarray, hi: np.ndarray, *, leaf_size: int = 4, bins: int = 16,
              defect: str = "", split: str = "sah") -> BVH:
    """The tree over primitives with bounds lo, hi (F, 3). split="median" builds the object-median
    tree (on the axis of widest centroid spread) that the SAH tree is measured against; defect
    "split_off_by_one" is the broken twin whose left children's boxes miss their split bin."""
    started = time.perf_counter()
    lo = np.ascontiguousarray(lo, dtype=np.float64)
    hi = np.ascontiguousarray(hi, dtype=np.float64)
    if lo.ndim != 2 or lo.shape[1] != 3 or lo.shape != hi.shape or len(lo) == 0:
        raise ValueError(f"build_bvh: lo and hi must be (F, 3) with F >= 1, got {lo.shape} and {hi.shape}")
    if len(lo) > INT32_LIMIT:
        raise ValueError(f"build_bvh: {len(lo)} primitives; the node layout's int32 words hold at most {INT32_LIMIT}")
    if leaf_size < 1 or bins < 2:
        raise ValueError(f"build_bvh: leaf_size must be >= 1 and bins >= 2, got {leaf_size} and {bins}")
    if defect not in DEFECTS or split not in SPLITS:
        raise ValueError(f"build_bvh: defect must be one of {DEFECTS} and split one of {SPLITS}")
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise ValueError("build_bvh: bounds must be finite")

    tree = _build_levels(lo, hi, leaf_size, bins, defect, split)
    if len(tree.start) > INT32_LIMIT:
        raise ValueError(f"build_bvh: {len(tree.start)} nodes; the node layout's int32 words hold at most {INT32_LIMIT}")
    nodes, depth = _layout(tree)
    sah = _sah_cost(tree)
    return BVH(nodes=nodes, order=tree.order, build_seconds=time.perf_counter() - started,
               sah_cost=sah, depth=depth)


# ---------------------------------------------------------------- the build, level by level

@dataclass
class _Tree:
    """The nodes in creation (breadth-first) order, before the depth-first layout."""
    order: np.ndarray
    start: np.ndarray       # (M,) first item in `order`
    count: np.ndarray       # (M,) items below the node
    box_lo: np.ndarray      # (M, 3) float64
    box_hi: np.ndarray
    axis: np.ndarray        # (M,) split axis, -1 for a leaf
    first: np.ndarray       # (M,) creation id of the first child (the second is first + 1), -1 for a leaf
    level_sizes: list[int]  # nodes per level, for the layout's level-by-level passes


def _area(lo: np.ndarray, hi: np.ndarray, axis: int = -1) -> np.ndarray:
    d = np.moveaxis(hi - lo, axis, 0)
    return 2.0 * (d[0] * d[1] + d[1] * d[2] + d[2] * d[0])


def _build_levels(lo, hi, leaf_size, bins, defect, split) -> _Tree:
    F = len(lo)
    cap = 4 * leaf_size
    order = np.empty(F, np.int64)
    # the items of the level's nodes, grouped by node, with their bounds as (3, N) rows
    items = np.arange(F, dtype=np.int64)
    ilo, ihi = lo.T.copy(), hi.T.copy()
    start = np.zeros(1, np.int64)                     # each node's first position in `order`
    count = np.full(1, F, np.int64)
    box_lo, box_hi = lo.min(axis=0, keepdims=True), hi.max(axis=0, keepdims=True)
    rec_start, rec_count, rec_lo, rec_hi, rec_axis, rec_first, sizes = [], [], [], [], [], [], []
    created = 1
    level = 0                                         # the depth of this level's nodes
    while len(start):
        n = len(start)
        offsets = np.cumsum(count) - count
        seg = np.repeat(np.arange(n), count)
        place = np.arange(len(items)) - offsets[seg]           # position within the node
        axis = np.full(n, -1, np.int64)
        left = np.ones(len(items), bool)
        left_lo = left_hi = None
        cand = np.flatnonzero(count > leaf_size)
        if len(cand):
            whole = len(cand) == n
            pick = slice(None) if whole else np.repeat(count > leaf_size, count)
            c = 0.5 * (ilo[:, pick] + ihi[:, pick])
            sub_offsets = np.cumsum(count[cand]) - count[cand]
            sub_seg = np.repeat(np.arange(len(cand)), count[cand])
            cmin = np.minimum.reduceat(c, sub_offsets, axis=1)
            ext = np.maximum.reduceat(c, sub_offsets, axis=1) - cmin
            sub_place = place[pick]
            if split == "median":
                on = np.argmax(ext, axis=0)
                axis[cand] = on
                by = np.lexsort((c[on[sub_seg], np.arange(len(sub_seg))], sub_seg))   # stable
                rank = np.empty_like(sub_place)
                rank[by] = sub_place
                go_left = rank < (count[cand] // 2)[sub_seg]
            else:
                on, cut, cost, b = _best_splits(c, ilo[:, pick], ihi[:, pick], sub_seg, cmin, ext,
                                                count[cand], _area(box_lo[cand], box_hi[cand]), bins)
                splits = np.isfinite(cost)                  # some split leaves neither side empty
                by_bin = splits & ((cost < count[cand]) | (count[cand] > cap))
                by_index = ~splits & (count[cand] > cap)    # all centroids equal: halve by index
                # near the depth limit, halve by index: the subtree is then balanced below it
                deep = by_bin & (level + _balanced_depth(count[cand], leaf_size) >= MAX_DEPTH)
                by_bin, by_index = by_bin & ~deep, by_index | deep
                axis[cand[by_bin]], axis[cand[by_index]] = on[by_bin], 0
                item_bin = b[on[sub_seg], np.arange(len(sub_seg))]
                go_left = np.where(by_index[sub_seg], sub_place < (count[cand] // 2)[sub_seg],
                                   item_bin <= cut[sub_seg])
                if defect == "split_off_by_one":
                    # the broken twin: the split bin's items go left, but the box is of the bins before it
                    left_lo, left_hi = np.full((n, 3), np.inf), np.full((n, 3), -np.inf)
                    before = by_bin[sub_seg] & (item_bin < cut[sub_seg])
                    if before.any():
                        ids = cand[sub_seg[before]]
                        for k in range(3):
                            np.minimum.at(left_lo[:, k], ids, ilo[k, pick][before])
                            np.maximum.at(left_hi[:, k], ids, ihi[k, pick][before])
            left[pick] = go_left
            left |= (axis < 0)[seg]                             # leaves keep their order

        # leaves: their items take their places in `order`
        done = (axis < 0)[seg]
        order[start[seg[done]] + place[done]] = items[done]
        is_split = axis >= 0
        parents = np.flatnonzero(is_split)
        first = np.full(n, -1, np.int64)
        first[parents] = created + 2 * np.arange(len(parents))
        rec_start.append(start), rec_count.append(count), rec_lo.append(box_lo), rec_hi.append(box_hi)
        rec_axis.append(axis), rec_first.append(first), sizes.append(n)
        created += 2 * len(parents)
        level += 1
        if not len(parents):
            break

        # the next level: both children of every split node, left items first, each side in its old order
        L = left.astype(np.int64)
        ahead = np.cumsum(L) - L
        lrank = ahead - ahead[offsets][seg]
        nleft = np.add.reduceat(L, offsets)
        keep = ~done
        kseg = seg[keep]
        new_count = count[parents]
        new_offsets = np.cumsum(new_count) - new_count
        slot = np.empty(n, np.int64)
        slot[parents] = new_offsets
        dest = slot[kseg] + np.where(left[keep], lrank[keep], nleft[kseg] + place[keep] - lrank[keep])
        source = np.empty(len(dest), np.int64)
        source[dest] = np.flatnonzero(keep)
        items, ilo, ihi = items[source], np.take(ilo, source, axis=1), np.take(ihi, source, axis=1)
        nl = nleft[parents]
        start = np.stack([start[parents], start[parents] + nl], axis=1).ravel()
        count = np.stack([nl, count[parents] - nl], axis=1).ravel()
        child_offsets = np.cumsum(count) - count
        box_lo = np.minimum.reduceat(ilo, child_offsets, axis=1).T.copy()
        box_hi = np.maximum.reduceat(ihi, child_offsets, axis=1).T.copy()
        if left_lo is not None:
            box_lo[0::2], box_hi[0::2] = left_lo[parents], left_hi[parents]
    return _Tree(order=order, start=np.concatenate(rec_start), count=np.concatenate(rec_count),
                 box_lo=np.concatenate(rec_lo), box_hi=np.concatenate(rec_hi),
                 axis=np.concatenate(rec_axis), first=np.concatenate(rec_first), level_sizes=sizes)


def _scan(op, x: np.ndarray) -> np.ndarray:
    """op.accumulate along axis 1, by a loop over that short axis (ten times faster in numpy 2)."""
    out = np.empty_like(x)
    out[:, 0] = x[:, 0]
    for j in range(1, x.shape[1]):
        op(out[:, j - 1], x[:, j], out=out[:, j])
    return out


def _balanced_depth(count: np.ndarray, leaf_size: int) -> np.ndarray:
    """The depth below a node of `count` items halved down to leaves of at most leaf_size."""
    leaves = -(-count // leaf_size)
    return np.ceil(np.log2(np.maximum(leaves, 1))).astype(np.int64)


def _best_splits(c, lo, hi, seg, cmin, ext, count, area, bins):
    """For each node (items grouped by seg; c, lo, hi as (3, N) rows; cmin, ext (3, n)): the split
    axis and bin (items in bins <= it go left) of least SAH cost 1 + (N_L A_L + N_R A_R) / A,
    that cost (inf where no split has both sides non-empty), and every item's bin on each axis."""
    n = len(count)
    with np.errstate(over="ignore"):
        scale = np.divide(bins, ext, out=np.zeros_like(ext), where=ext > 0)
    usable = (ext > 0) & np.isfinite(scale)           # (a spread of denormals is no spread)
    scale[~usable] = 0.0
    b = np.empty(c.shape, np.int64)                                                      # (3, N)
    for a in range(3):
        np.minimum(((c[a] - cmin[a, seg]) * scale[a, seg]).astype(np.int64), bins - 1, out=b[a])
    out_axis, out_bin, out_cost = np.zeros(n, np.int64), np.zeros(n, np.int64), np.full(n, np.inf)
    per = max(1, BIN_SLOTS // (3 * bins))
    bounds = np.searchsorted(seg, np.arange(0, n + per, per).clip(max=n))
    for j, a0 in enumerate(range(0, n, per)):
        a1 = min(n, a0 + per)
        i0, i1 = bounds[j], bounds[j + 1]
        m = a1 - a0
        slots = bins * 3 * m
        # slot (bin, axis, node): bins outermost, so the prefix scans run over long rows
        key = (b[:, i0:i1] * 3 + np.arange(3)[:, None]) * m + (seg[i0:i1] - a0)
        cnt = np.bincount(key.ravel(), minlength=slots).reshape(bins, 3, m)
        bmin, bmax = np.full((3, slots), np.inf), np.full((3, slots), -np.inf)
        for k in range(3):
            for a in range(3):
                np.minimum.at(bmin[k], key[a], lo[k, i0:i1])
                np.maximum.at(bmax[k], key[a], hi[k, i0:i1])
        bmin, bmax = bmin.reshape(3, bins, 3, m), bmax.reshape(3, bins, 3, m)
        lmin, lmax = _scan(np.minimum, bmin)[:, :-1], _scan(np.maximum, bmax)[:, :-1]
        rmin = _scan(np.minimum, bmin[:, ::-1])[:, -2::-1]
        rmax = _scan(np.maximum, bmax[:, ::-1])[:, -2::-1]
        ncl = np.cumsum(cnt, axis=0)[:-1]                                    # (bins - 1, 3, m)
        ncr = count[a0:a1] - ncl
        with np.errstate(invalid="ignore"):
            al = np.where(ncl > 0, _area(lmin, lmax, axis=0), 0.0)
            ar = np.where(ncr > 0, _area(rmin, rmax, axis=0), 0.0)
        whole = area[a0:a1]
        cost = 1.0 + (ncl * al + ncr * ar) / np.where(whole > 0, whole, 1.0)
        cost[(ncl == 0) | (ncr == 0) | ~usable[:, a0:a1][None]] = np.inf
        flat = cost.reshape(-1, m)
        best = np.argmin(flat, axis=0)
        out_bin[a0:a1], out_axis[a0:a1] = best // 3, best % 3
        out_cost[a0:a1] = flat[best, np.arange(m)]
    return out_axis, out_bin, out_cost, b


# ---------------------------------------------------------------- layout and cost

def _outward32(x: np.ndarray, toward: float) -> np.ndarray:
    """x as float32, nudged one float32 step toward `toward` wherever rounding moved it the other way."""
    with np.errstate(over="ignore"):             # beyond float32's range: an infinite bound, still outward
        f = x.astype(np.float32)
    moved = (f > x) if toward < 0 else (f < x)
    return np.where(moved, np.nextafter(f, np.float32(toward)), f)


def _layout(tree: _Tree) -> tuple[np.ndarray, int]:
    M = len(tree.start)
    leaf = tree.axis < 0
    bounds = np.cumsum([0] + tree.level_sizes)
    levels = [np.arange(bounds[i], bounds[i + 1]) for i in range(len(tree.level_sizes))]
    size = np.ones(M, np.int64)                   # nodes in each subtree
    for ids in reversed(levels):
        inner = ids[~leaf[ids]]
        f = tree.first[inner]
        size[inner] = 1 + size[f] + size[f + 1]
    dfs = np.zeros(M, np.int64)
    for ids in levels:
        inner = ids[~leaf[ids]]
        f = tree.first[inner]
        dfs[f] = dfs[inner] + 1
        dfs[f + 1] = dfs[inner] + 1 + size[f]
    nodes = np.zeros((M, 8), np.float32)
    nodes[dfs, 0:3] = _outward32(tree.box_lo, -np.inf)
    nodes[dfs, 3:6] = _outward32(tree.box_hi, np.inf)
    words = nodes.view(np.int32)
    second = np.zeros(M, np.int64)
    second[~leaf] = dfs[tree.first[~leaf] + 1]
    words[dfs, 6] = np.where(leaf, tree.start, second)
    words[dfs, 7] = np.where(leaf, tree.count, -(tree.axis + 1))
    return nodes, len(levels) - 1


def _sah_cost(tree: _Tree) -> float:
    with np.errstate(invalid="ignore"):
        area = np.where(tree.box_hi[:, 0] >= tree.box_lo[:, 0], _area(tree.box_lo, tree.box_hi), 0.0)
    root = area[0] if area[0] > 0 else 1.0
    per = np.where(tree.axis < 0, tree.count, 1)
    return float((per * area).sum() / root)


def tree_depth(nodes: np.ndarray) -> int:
    """The deepest node's depth, read from the layout itself."""
    words = nodes.view(np.int32)
    depth, frontier = 0, np.zeros(1, np.int64)
    while True:
        inner = frontier[words[frontier, 7] < 0]
        if not len(inner):
            return depth
        frontier = np.concatenate([inner + 1, words[inner, 6].astype(np.int64)])
        depth += 1


# ---------------------------------------------------------------- the host's ray cast

SLACK = 1e-9      # relative: a far box is skipped only when entered clearly beyond the nearest hit


def moller_trumbore(v0, e1, e2, o, d) -> np.ndarray:
    """Distances t along rays o + t d to triangles (v0, v0 + e1, v0 + e2), pairwise over rows;
    inf where missed (t > 0, u >= 0, v >= 0, u + v <= 1; either side)."""
    px = d[:, 1] * e2[:, 2] - d[:, 2] * e2[:, 1]
    py = d[:, 2] * e2[:, 0] - d[:, 0] * e2[:, 2]
    pz = d[:, 0] * e2[:, 1] - d[:, 1] * e2[:, 0]
    det = e1[:, 0] * px + e1[:, 1] * py + e1[:, 2] * pz
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = 1.0 / det
        tx, ty, tz = o[:, 0] - v0[:, 0], o[:, 1] - v0[:, 1], o[:, 2] - v0[:, 2]
        u = (tx * px + ty * py + tz * pz) * inv
        qx = ty * e1[:, 2] - tz * e1[:, 1]
        qy = tz * e1[:, 0] - tx * e1[:, 2]
        qz = tx * e1[:, 1] - ty * e1[:, 0]
        v = (d[:, 0] * qx + d[:, 1] * qy + d[:, 2] * qz) * inv
        t = (e2[:, 0] * qx + e2[:, 1] * qy + e2[:, 2] * qz) * inv
        hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & np.isfinite(t)
    return np.where(hit, t, np.inf)


def _box_entry(box: np.ndarray, o: np.ndarray, inv: np.ndarray, still: np.ndarray | None) -> np.ndarray:
    """Where each ray enters its box (rows of `box`: min, max as float64), inf where it misses.
    `still`: where a direction component is 0 (None if nowhere), the slab is all or nothing."""
    with np.errstate(over="ignore", invalid="ignore"):
        t0 = (box[:, 0:3] - o) * inv
        t1 = (box[:, 3:6] - o) * inv
        lo, hi = np.minimum(t0, t1), np.maximum(t0, t1)
        if still is not None:
            inside = (box[:, 0:3] <= o) & (o <= box[:, 3:6])
            lo = np.where(still, np.where(inside, -np.inf, np.inf), lo)
            hi = np.where(still, np.where(inside, np.inf, -np.inf), hi)
        # (column by column: numpy's reductions over a short axis are slow)
        near = np.maximum(np.maximum(lo[:, 0], lo[:, 1]), lo[:, 2])
        far = np.minimum(np.minimum(hi[:, 0], hi[:, 1]), hi[:, 2])
        far = far + np.abs(far) * 4e-16        # a few ulps: rays grazing a box's face still enter it
    return np.where((near <= far) & (far >= 0), near, np.inf)


def cast_bvh(bvh: BVH, v0, e1, e2, o, d) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hits of rays (o, d) (R, 3) on triangles v0, e1, e2 (F, 3) in leaf order: t (R,),
    inf where none, and the leaf-order index k (R,), -1 where none. Ties in t go to the lower k,
    as a brute-force argmin would. All rays walk the tree in lockstep, each with its own stack."""
    v0, e1, e2 = (np.asarray(x, dtype=np.float64) for x in (v0, e1, e2))
    o, d = np.asarray(o, dtype=np.float64), np.asarray(d, dtype=np.float64)
    R, F = len(o), len(bvh.order)
    if any(x.shape != (F, 3) for x in (v0, e1, e2)) or o.shape != (R, 3) or d.shape != (R, 3):
        raise ValueError(f"cast_bvh: triangles must be ({F}, 3) in leaf order and rays (R, 3), got "
                         f"{v0.shape}, {e1.shape}, {e2.shape} and {o.shape}, {d.shape}")
    words = bvh.nodes.view(np.int32)
    w6, w7 = words[:, 6].astype(np.int64), words[:, 7].astype(np.int64)
    boxes = bvh.nodes[:, :6].astype(np.float64)
    with np.errstate(divide="ignore"):
        inv = 1.0 / d
    still = d == 0
    any_still = bool(still.any())
    S = (bvh.depth if bvh.depth >= 0 else tree_depth(bvh.nodes)) + 2      # stack slots per ray
    stack, stack_t = np.zeros(R * S, np.int64), np.zeros(R * S)          # ray r's at r * S ...
    sp = np.zeros(R, np.int64)
    best_t, best_k = np.full(R, np.inf), np.full(R, -1, np.int64)
    entry = _box_entry(np.broadcast_to(boxes[0], (R, 6)), o, inv, still if any_still else None)
    live = np.flatnonzero(entry < np.inf)
    stack[live * S], stack_t[live * S], sp[live] = 0, entry[live], 1
    while len(live):
        top = sp[live] - 1
        sp[live] = top
        at = live * S + top
        node = stack[at]
        keep = stack_t[at] <= best_t[live] * (1 + SLACK)
        rays, node = live[keep], node[keep]
        at_leaf = w7[node] > 0
        if at_leaf.any():
            _leaf_hits(rays[at_leaf], node[at_leaf], w6, w7, v0, e1, e2, o, d, best_t, best_k)
            rays, node = rays[~at_leaf], node[~at_leaf]
        n = len(rays)
        if n:
            first, second = node + 1, w6[node]
            ahead = d[rays, -w7[node] - 1] >= 0             # the first child is the lower side
            near = np.where(ahead, first, second)
            far = np.where(ahead, second, first)
            both = np.concatenate([far, near])
            twice = np.concatenate([rays, rays])
            t = _box_entry(boxes[both], o[twice], inv[twice], still[twice] if any_still else None)
            push = (t <= np.tile(best_t[rays] * (1 + SLACK), 2)) & (t < np.inf)
            for half in (slice(0, n), slice(n, 2 * n)):      # far first, so near is on top
                p = push[half]
                r = rays[p]
                at = r * S + sp[r]
                stack[at], stack_t[at] = both[half][p], t[half][p]
                sp[r] += 1
        live = live[sp[live] > 0]
    return best_t, best_k


def _leaf_hits(rays, node, w6, w7, v0, e1, e2, o, d, best_t, best_k) -> None:
    n = w7[node]
    pair_ray = np.repeat(rays, n)
    offsets = np.cumsum(n) - n
    k = np.arange(int(n.sum()), dtype=np.int64) + np.repeat(w6[node] - offsets, n)
    t = moller_trumbore(v0[k], e1[k], e2[k], o[pair_ray], d[pair_ray])
    hit = t < np.inf
    pair_ray, k, t = pair_ray[hit], k[hit], t[hit]
    if not len(t):
        return
    # the lexicographic least (t, k) per ray, over what it had and this leaf's hits
    old_t, old_k = best_t[rays], best_k[rays]
    np.minimum.at(best_t, pair_ray, t)
    none = np.iinfo(np.int64).max
    best_k[rays] = np.where(old_t == best_t[rays], old_k, none)
    tied = t == best_t[pair_ray]
    np.minimum.at(best_k, pair_ray[tied], k[tied])
