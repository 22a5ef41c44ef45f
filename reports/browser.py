"""Open a report in headless Chromium (Debian's `chromium`, driven by Playwright): for the
test that the report loads offline with no console error, and for README's screenshot.

    python -m reports.browser REPORT.html SHOT.png [--width 1200] [--height 1500] [--full | --selector CSS] [--layout]

Playwright's own browser download is never used (`playwright install` needs a CDN)."""
from __future__ import annotations

import argparse
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/lib/chromium/chromium")


def find_chromium() -> str | None:
    """The Chromium binary: $CHROMIUM, else Debian's, else one on PATH."""
    env = os.environ.get("CHROMIUM")
    if env and os.access(env, os.X_OK):
        return env
    for c in CANDIDATES:
        if os.access(c, os.X_OK):
            return c
    return shutil.which("chromium") or shutil.which("chromium-browser")


@dataclass
class PageLoad:
    url: str
    requests: list[str] = field(default_factory=list)    # every request the page made
    blocked: list[str] = field(default_factory=list)     # those that were not the file itself
    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    title: str = ""
    summary_rows: int = 0
    summary_visible: bool = False
    overflowing: list[str] = field(default_factory=list)     # tables wider than their box (with check_layout)
    broken_words: list[str] = field(default_factory=list)    # words of table cells split across lines
    text: str = ""                  # the body as a reader sees it, every <details> open (innerText)


# With every <details> open: each table that is wider than the box it sits in (a scrolling
# div, or its parent), and each word of a table cell that the browser split across lines. A
# word ends at white space, at a <wbr> (case ids) and after a hyphen between letters
# ("row-fail"), not inside a number ("7.1e-05").
_LAYOUT_JS = r"""() => {
  document.querySelectorAll('details').forEach(d => { d.open = true; });
  const name = t => t.id || (t.caption ? t.caption.textContent.slice(0, 60) : t.className || 'table');
  const overflowing = [], broken = [];
  for (const t of document.querySelectorAll('table')) {
    const box = t.closest('.scroll') || t.parentElement;
    if (box.scrollWidth > box.clientWidth + 1 || t.getBoundingClientRect().right > box.getBoundingClientRect().right + 1)
      overflowing.push(`${name(t)}: ${t.scrollWidth} px in ${box.clientWidth} px`);
  }
  if (document.documentElement.scrollWidth > window.innerWidth)
    overflowing.push(`page: ${document.documentElement.scrollWidth} px in ${window.innerWidth} px`);
  for (const cell of document.querySelectorAll('th, td')) {
    const walk = document.createTreeWalker(cell, NodeFilter.SHOW_TEXT);
    for (let n = walk.nextNode(); n; n = walk.nextNode()) {
      for (const m of n.data.matchAll(/\S+?(?:(?<=[A-Za-z_]-)(?=[A-Za-z])|(?=\s)|$)/g)) {
        const r = document.createRange();
        r.setStart(n, m.index);
        r.setEnd(n, m.index + m[0].length);
        const tops = new Set([...r.getClientRects()].filter(x => x.width > 0).map(x => Math.round(x.top)));
        if (tops.size > 1) broken.push(m[0]);
      }
    }
  }
  return [overflowing, broken];
}"""

_TEXT_JS = "() => { document.querySelectorAll('details').forEach(d => { d.open = true; }); return document.body.innerText; }"


def open_report(path: Path, *, screenshot: Path | None = None, width: int = 1200, height: int = 1500,
                full_page: bool = False, selector: str | None = None, check_layout: bool = False) -> PageLoad:
    """Load the report from a local file with every other request blocked, and collect what
    a reader's browser would complain about; with check_layout, also the tables that do not
    fit the window's width and the words of their cells split across lines (after the
    screenshot, which shows the page as it opens)."""
    from playwright.sync_api import sync_playwright
    exe = find_chromium()
    if exe is None:
        raise FileNotFoundError("no Chromium binary (install Debian's chromium, or set CHROMIUM)")
    url = Path(path).resolve().as_uri()
    out = PageLoad(url)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page(viewport={"width": width, "height": height})

            def route(r):
                out.requests.append(r.request.url)
                if r.request.url == url:
                    r.continue_()
                else:
                    out.blocked.append(r.request.url)
                    r.abort()

            page.route("**/*", route)
            page.on("console", lambda m: out.console_errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: out.page_errors.append(str(e)))
            page.goto(url, wait_until="load")
            out.title = page.title()
            table = page.locator("#summary-table")
            out.summary_visible = table.is_visible()
            out.summary_rows = table.locator("tbody tr").count()
            if screenshot is not None and selector:
                page.locator(selector).first.screenshot(path=str(screenshot))
            elif screenshot is not None:
                page.screenshot(path=str(screenshot), full_page=full_page)
            out.text = page.evaluate(_TEXT_JS)
            if check_layout:
                out.overflowing, out.broken_words = page.evaluate(_LAYOUT_JS)
        finally:
            browser.close()
    return out


def main(argv: list[str] | None = None) -> int:
    a = argparse.ArgumentParser(prog="python -m reports.browser", description="screenshot a report")
    a.add_argument("report", type=Path)
    a.add_argument("png", type=Path)
    a.add_argument("--width", type=int, default=1200)
    a.add_argument("--height", type=int, default=1500)
    a.add_argument("--full", action="store_true", help="the whole page, not the first screen")
    a.add_argument("--selector", help="only the first element matching this CSS selector")
    a.add_argument("--layout", action="store_true",
                   help="also list tables wider than the window and words of cells split across lines (exit 1 if any)")
    args = a.parse_args(argv)
    r = open_report(args.report, screenshot=args.png, width=args.width, height=args.height, full_page=args.full,
                     selector=args.selector, check_layout=args.layout)
    print(f"{args.png}: {r.summary_rows} summary rows, {len(r.blocked)} blocked requests, "
          f"{len(r.console_errors)} console errors")
    for t in r.overflowing:
        print(f"  too wide: {t}")
    if r.broken_words:
        print(f"  {len(r.broken_words)} words split across lines: {', '.join(sorted(set(r.broken_words))[:20])}")
    return 0 if not (r.blocked or r.console_errors or r.page_errors or r.overflowing or r.broken_words) else 1


if __name__ == "__main__":
    raise SystemExit(main())
