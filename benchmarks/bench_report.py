"""Size and load time of report.html pages in headless Chromium (SwiftShader WebGL).

Usage::

    .venv/bin/python benchmarks/bench_report.py PAGE.html [PAGE.html ...] [--repeat 3]

For each page: its size (bytes, and against the budget
``geotrack.report.page.SIZE_BUDGET_BYTES``) and the time from navigation to
the map being idle with every layer drawn (``window.geotrackReport.ready``),
best of ``--repeat`` loads in a fresh page of one browser (Debian's
``/usr/bin/chromium`` through Playwright; nothing else is requested).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from geotrack.report.page import HEADLESS_CHROMIUM_ARGS, SIZE_BUDGET_BYTES


def load_seconds(browser: object, page: Path, repeat: int) -> float:
    """Best time (s) from navigation to the report's map idle, over ``repeat`` fresh pages."""
    best = float("inf")
    for _ in range(repeat):
        tab = browser.new_page(viewport={"width": 1280, "height": 900})  # type: ignore[attr-defined]
        start = time.perf_counter()
        tab.goto(page.resolve().as_uri())
        tab.wait_for_function(
            "window.geotrackReport && window.geotrackReport.ready", timeout=120_000
        )
        best = min(best, time.perf_counter() - start)
        tab.close()
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pages", nargs="+", type=Path)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path="/usr/bin/chromium", headless=True, args=list(HEADLESS_CHROMIUM_ARGS)
        )
        for page in args.pages:
            size = page.stat().st_size
            seconds = load_seconds(browser, page, args.repeat)
            print(
                f"{page}: {size / 1e6:.2f} MB ({size / SIZE_BUDGET_BYTES:.0%} of the budget), "
                f"loaded in {seconds:.2f} s (best of {args.repeat})"
            )
        browser.close()


if __name__ == "__main__":
    main()
