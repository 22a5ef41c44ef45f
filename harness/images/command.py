"""`python -m harness images TEST REFERENCE`: read both (inputs.py), test them (compare.py),
measure their colour differences (colour_diff.py), and write the maps, a JSON summary and an
HTML page to one folder, every file atomically. Exit 0 if they estimate the same image, 1 if not;
bad input raises HarnessError (exit 2)."""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..core.atomic import replace_atomic, write_atomic
from .colour_diff import colour_difference, delta_e_map
from .compare import DEFAULT_ALPHA, ImageComparison, compare_images
from .inputs import Input, apply_mask, read_input
from .io import auto_exposure, blocks_to_pixels, data_uri, p_map, png_bytes, signed_map, srgb, write_channels, z_map

DEFAULT_OUT = Path("images-report")
FILES = ("index.html", "summary.json", "test.png", "reference.png", "difference.exr", "difference.png",
         "z.exr", "z.png", "pvalue.exr", "pvalue.png", "fdr.png", "deltaE.exr", "deltaE.png")


def _num(x: float) -> float | str | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else ("inf" if x > 0 else "-inf" if x < 0 else None)


def _input_summary(i: Input) -> dict[str, Any]:
    return {"argument": i.label, "files": [str(p) for p in i.paths], "kind": i.kind, "description": i.describe(),
            "renders": i.renders, "spp": i.spp, "image_mean": [float(x) for x in i.mean.mean(axis=(0, 1))]}


def summarise(c: ImageComparison, colour: dict[str, float], exposure: float) -> dict[str, Any]:
    t = c.result
    d_abs, d_rel = c.detectable_bias()
    h, w = c.test.shape
    dof = np.broadcast_to(t.dof, t.p.shape)
    return {
        "verdict": "same" if c.same else "differ", "p_value": c.p_value, "alpha": c.alpha, "fdr": c.fdr,
        "width": w, "height": h, "pixels": w * h, "block_side": t.side, "blocks": t.blocks,
        "blocks_x": int(t.p.shape[1]), "blocks_y": int(t.p.shape[0]), "side_reason": c.side_reason,
        "test": _input_summary(c.test), "reference": _input_summary(c.reference),
        "one_sample": c.reference.exact,
        "distribution": "normal" if np.all(np.isinf(dof)) else "Student's t (Welch–Satterthwaite)",
        "median_dof": _num(np.median(dof)), "blocks_p": c.blocks_p, "image_p": c.image_p,
        "image_z": [float(x) for x in t.image_z], "image_dof": [_num(x) for x in np.broadcast_to(t.image_dof, (3,))],
        "worst": c.worst, "max_abs_z": float(np.max(np.abs(c.z_equivalent))),
        "holm_rejected_blocks": int((t.adjusted.min(axis=-1) <= c.alpha / 2).sum()),
        "fdr_blocks": int(c.discoveries.sum()),
        "detectable_bias": d_abs, "detectable_relative_bias": d_rel,
        "resolution": max(c.test.rounding, c.reference.rounding),
        "exposure": exposure, "delta_e": colour,
        "summary": c.summary(),
    }


def _png(path: Path, rgb8: np.ndarray) -> bytes:
    data = png_bytes(rgb8)
    replace_atomic(path, lambda tmp: Path(tmp).write_bytes(data))
    return data


def write_outputs(c: ImageComparison, out: Path, command: list[str] | None = None, masked: int = 0) -> dict[str, Any]:
    """Every file of FILES into `out`; the summary dict (masked: the pixels a mask left out)."""
    from reports.images import render_images
    out = Path(out)
    t = c.result
    shape = c.test.shape
    ev = auto_exposure(c.reference.mean)
    cd = colour_difference(c.test.mean, c.reference.mean, ev)
    s = summarise(c, cd.percentiles(), ev)
    s["command"] = command
    s["masked_pixels"] = masked
    diff = c.test.mean - c.reference.mean
    var = c.test.moments.sem2 + (c.reference.moments.sem2 if not c.reference.exact else 0.0)
    write_channels(out / "difference.exr", np.concatenate([diff, var], axis=-1),
                   ("R", "G", "B", "variance.R", "variance.G", "variance.B"))
    zpx = blocks_to_pixels(c.z_equivalent, t.side, shape)
    write_channels(out / "z.exr", zpx, ("R", "G", "B"), {"block_side": t.side})
    write_channels(out / "pvalue.exr", np.concatenate([blocks_to_pixels(a, t.side, shape) for a in
                                                       (t.p, t.adjusted, c.q)], axis=-1),
                   ("R", "G", "B", "holm.R", "holm.G", "holm.B", "q.R", "q.G", "q.B"), {"block_side": t.side})
    write_channels(out / "deltaE.exr", cd.delta_e[..., None], ("Y",))
    lum = diff @ np.array([0.2126, 0.7152, 0.0722])
    scale = float(np.percentile(np.abs(lum), 99)) or 1.0
    faded = (0.35 * srgb(c.reference.mean, ev) + 0.65 * 255).astype(np.uint8)
    found = blocks_to_pixels(c.discoveries.astype(float), t.side, shape)[..., None]
    fdr_img = np.where(found > 0, np.array([178, 24, 43], dtype=np.uint8), faded).astype(np.uint8)
    pngs = {
        "test": _png(out / "test.png", srgb(c.test.mean, ev)),
        "reference": _png(out / "reference.png", srgb(c.reference.mean, ev)),
        "difference": _png(out / "difference.png", signed_map(lum, scale)),
        "z": _png(out / "z.png", z_map(c.z_equivalent, t.side)[:shape[0], :shape[1]]),
        "pvalue": _png(out / "pvalue.png", p_map(t.p, t.side)[:shape[0], :shape[1]]),
        "fdr": _png(out / "fdr.png", fdr_img),
        "deltaE": _png(out / "deltaE.png", delta_e_map(cd.delta_e)),
    }
    s["difference_scale"] = scale
    write_atomic(out / "summary.json", json.dumps(s, indent=1, default=_num) + "\n")
    write_atomic(out / "index.html", render_images(s, {k: data_uri(v) for k, v in pngs.items()}))
    return s


def run_images(test: str, reference: str, *, test_variance: Path | None = None,
               reference_variance: Path | None = None, alpha: float = DEFAULT_ALPHA, fdr: float | None = None,
               block: int | None = None, out: Path = DEFAULT_OUT, command: list[str] | None = None) -> tuple[int, str]:
    """The command: (exit code, its one-line summary)."""
    t0 = time.perf_counter()
    a = read_input(test, "test", test_variance)
    b = read_input(reference, "reference", reference_variance)
    a, b, masked = apply_mask(a, b)
    c = compare_images(a, b, alpha=alpha, fdr=fdr, side=block)
    s = write_outputs(c, out, command, masked)
    left_out = f"; {masked} of {s['pixels']} pixels left out by the mask (no truth there)" if masked else ""
    line = f"{s['summary']}{left_out}; ΔE00 median {s['delta_e']['p50']:.2g}, max {s['delta_e']['max']:.2g} " \
           f"({time.perf_counter() - t0:.1f} s); {Path(out) / 'index.html'}"
    return (0 if c.same else 1), line
