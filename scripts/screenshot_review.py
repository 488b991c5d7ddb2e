"""Screenshot a `jarfix review` page in headless Chromium (Debian's chromium, driven by Playwright).

Usage:
  python scripts/screenshot_review.py REVIEW.html OUT.png [--size 1280,860] [--keys jj]
      (--keys: keys pressed first, e.g. "j" to show the second proposal)
"""

from __future__ import annotations

import argparse
from pathlib import Path

from playwright.sync_api import sync_playwright

CHROMIUM = "/usr/bin/chromium"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("page")
    ap.add_argument("png")
    ap.add_argument("--size", default="1280,860")
    ap.add_argument("--keys", default="")
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split(","))
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": width, "height": height})
        page.goto(Path(args.page).resolve().as_uri())
        for key in args.keys:
            page.keyboard.press(key)
        page.wait_for_function("() => [...images.values()].every(im => im.complete)")
        page.screenshot(path=args.png)
        browser.close()


if __name__ == "__main__":
    main()
