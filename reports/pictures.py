"""The report's images: small previews inline, so the page opens alone and stays small; the
full images of those that were shrunk in a folder beside it, linked from their previews.

The JSON holds each image as a PNG data URI at the render's own resolution (older results
enlarged small renders by repeating pixels: that is undone here, losslessly)."""
from __future__ import annotations

import base64
import io
import math
import re
from dataclasses import dataclass, field
from urllib.parse import quote

import numpy as np

PREVIEW_SIDE = 128       # inline images are at most this many pixels a side (shown at 256 CSS px)
THUMB_SIDE = 64          # a BDPT strategy's picture (shown at 128 CSS px)
_DATA = re.compile(r"data:image/png;base64,(.*)", re.S)


def _decode(uri: str) -> np.ndarray | None:
    from PIL import Image
    m = _DATA.fullmatch(uri)
    if m is None:
        return None
    with Image.open(io.BytesIO(base64.b64decode(m.group(1)))) as im:
        return np.asarray(im.convert("RGB"))


def _unrepeat(a: np.ndarray) -> np.ndarray:
    """The image before an enlargement by repeating each pixel k×k, if it was one."""
    h, w = a.shape[:2]
    for k in range(math.gcd(h, w), 1, -1):
        if h % k or w % k:
            continue
        small = a[::k, ::k]
        if np.array_equal(np.repeat(np.repeat(small, k, axis=0), k, axis=1), a):
            return small
    return a


def _encode(a: np.ndarray) -> tuple[str, bytes]:
    """The smaller of PNG (flat maps) and JPEG (noisy renders) as (mime type, bytes)."""
    from PIL import Image
    im = Image.fromarray(np.ascontiguousarray(a))
    out = []
    for mime, kw in (("image/png", {"format": "PNG", "optimize": True}),
                     ("image/jpeg", {"format": "JPEG", "quality": 88, "optimize": True})):
        buf = io.BytesIO()
        im.save(buf, **kw)
        out.append((len(buf.getvalue()), mime, buf.getvalue()))
    _, mime, data = min(out)
    return mime, data


def _png(a: np.ndarray) -> bytes:
    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(a)).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


@dataclass
class Pictures:
    """Previews for the page; `files` are the full images to write into `folder` (a URL
    relative to the page), or nothing when there is no folder (the page alone).

    A preview shown more than once (a z map in the table and in its case, a reference render
    beside each render that must agree with it) is written once, as a CSS class: render the
    page once to count (`uses`), then `share()`, then render it again."""
    folder: str | None = None
    files: dict[str, bytes] = field(default_factory=dict)
    uses: dict[str, int] = field(default_factory=dict)
    shared: dict[str, str] = field(default_factory=dict)      # preview src -> CSS class
    _done: dict[tuple[str, str, int], dict] = field(default_factory=dict)

    def show(self, uri: str | None, name: str, side: int = PREVIEW_SIDE) -> dict[str, str | int | None]:
        """{"src": inline preview, "full": link to the full image or None, "width", "height"
        (the full image's pixels), "class": the CSS class that holds the preview if shared};
        a URI that is no PNG (or None) is passed through."""
        key = (uri or "", name, side)
        if key not in self._done:
            self._done[key] = self._preview(uri, name, side)
        im = self._done[key]
        self.uses[im["src"]] = self.uses.get(im["src"], 0) + 1
        return {**im, "class": self.shared.get(im["src"])}

    def share(self) -> None:
        """Previews used more than once become classes (in the order of their first use)."""
        self.shared = {src: f"pic{k}" for k, src in enumerate(s for s, n in self.uses.items() if n > 1 and s)}
        self.uses = {}

    def css(self) -> str:
        return "".join(f".{c}{{background-image:url({src})}}" for src, c in self.shared.items())

    def _preview(self, uri: str | None, name: str, side: int) -> dict[str, str | int | None]:
        a = _decode(uri) if uri else None
        if a is None:
            return {"src": uri or "", "full": None, "width": None, "height": None}
        stored = a.shape
        a = _unrepeat(a)
        h, w = a.shape[:2]
        if max(h, w) <= side:
            return {"src": uri if a.shape == stored else _uri("image/png", _png(a)),
                    "full": None, "width": w, "height": h}
        from PIL import Image
        factor = math.ceil(max(h, w) / side)
        small = np.asarray(Image.fromarray(np.ascontiguousarray(a)).reduce(factor))
        full = None
        if self.folder is not None:
            file = f"{name}.png"
            self.files[file] = _png(a)
            full = f"{quote(self.folder)}/{file}"
        return {"src": _uri(*_encode(small)), "full": full, "width": w, "height": h}


def _uri(mime: str, data: bytes) -> str:
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")
