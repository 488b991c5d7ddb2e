"""How fast the review page is with many proposals: the page of a `jarfix review` run with its
proposals repeated to N (their frame images pointing at files that do not exist, so only the page's
own work counts), opened in headless Chromium (Debian's chromium through Playwright).

Usage:
  python scripts/bench_review_page.py REVIEW_DIR [--proposals 1000,5000,20000] [--keys 200]

Prints, per N: the page's size, the time from navigation to the first proposal drawn, and the mean
time per decision (record it, count, move on, draw the next): measured in the page, and as key presses
sent by Playwright (which adds its round trip).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

CHROMIUM = "/usr/bin/chromium"
DATA_TAG = '<script type="application/json" id="data">'


def repeated_page(html: str, n: int) -> str:
    """``html`` (a review.html) with its proposals repeated to ``n``."""
    start = html.index(DATA_TAG) + len(DATA_TAG)
    end = html.index("</script>", start)
    data = json.loads(html[start:end])
    views, props = data["views"], data["decisions"]["proposals"]
    data["views"] = [
        dict(views[i % len(views)], images=[f"missing/{i}_{j}.jpg" for j in range(len(views[i % len(views)]["rows"]))])
        for i in range(n)
    ]
    data["decisions"]["proposals"] = [dict(props[i % len(props)], id=i) for i in range(n)]
    return html[:start] + json.dumps(data, separators=(",", ":")).replace("</", "<\\/") + html[end:]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("review_dir")
    ap.add_argument("--proposals", default="1000,5000,20000")
    ap.add_argument("--keys", type=int, default=200)
    args = ap.parse_args()
    html = (Path(args.review_dir) / "review.html").read_text()
    with sync_playwright() as p, tempfile.TemporaryDirectory() as tmp:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        for n in (int(v) for v in args.proposals.split(",")):
            path = Path(tmp) / f"review_{n}.html"
            path.write_text(repeated_page(html, n))
            page = browser.new_page()
            t0 = time.perf_counter()
            page.goto(path.as_uri())
            page.wait_for_function("() => document.getElementById('left') !== null")
            loaded = time.perf_counter() - t0
            t0 = time.perf_counter()
            for _ in range(args.keys):
                page.keyboard.press("a")
            page.wait_for_function(f"() => document.getElementById('left').textContent === '{n - args.keys}'")
            per_key = (time.perf_counter() - t0) / args.keys
            in_page = page.evaluate(f"""() => {{
                const t0 = performance.now();
                for (let i = 0; i < {args.keys}; i++) decide("reject");
                return (performance.now() - t0) / {args.keys}; }}""")
            print(
                f"{n} proposals: page {path.stat().st_size / 1e6:.1f} MB, first proposal drawn after "
                f"{loaded:.2f} s; per decision (record, count, draw the next): {in_page:.1f} ms in the page, "
                f"{1000 * per_key:.1f} ms as a key press sent by Playwright (means of {args.keys})"
            )
            page.close()
        browser.close()


if __name__ == "__main__":
    main()
