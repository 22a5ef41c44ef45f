"""Open a report in headless Chromium (Debian's `chromium`, driven by Playwright): for the
test that the report loads offline with no console error, and for README's screenshot.

    python -m reports.browser REPORT.html SHOT.png [--width 1200] [--height 1500] [--full | --selector CSS]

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


def open_report(path: Path, *, screenshot: Path | None = None, width: int = 1200, height: int = 1500,
                full_page: bool = False, selector: str | None = None) -> PageLoad:
    """Load the report from a local file with every other request blocked, and collect what
    a reader's browser would complain about."""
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
    args = a.parse_args(argv)
    r = open_report(args.report, screenshot=args.png, width=args.width, height=args.height, full_page=args.full,
                     selector=args.selector)
    print(f"{args.png}: {r.summary_rows} summary rows, {len(r.blocked)} blocked requests, "
          f"{len(r.console_errors)} console errors")
    return 0 if not (r.blocked or r.console_errors or r.page_errors) else 1


if __name__ == "__main__":
    raise SystemExit(main())
