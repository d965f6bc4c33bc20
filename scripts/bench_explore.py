#!/usr/bin/env python3
"""Benchmark of `aurora explore` (issue 28): for a run directory, the time to write the page,
its size (and per archive row), and in headless Debian chromium the time until the page is
drawn and usable (`explorer.ready`, from navigation start), until its trajectories are
unpacked, and the time a hover takes (the handler's own time, `explorer.timing.hover_ms`, and
the round trip of a real mouse move as playwright sees it), over many members.

    python scripts/bench_explore.py RUN_DIR [--aurora target/release/aurora] [--repeats 5]

Needs playwright (pip) and /usr/bin/chromium (Debian); never `playwright install`. Prints
medians over the repeats. The targets of the issue: open < 2 s, hover < 50 ms, < 30 MB.
"""

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-sync",
         "--disable-background-networking", "--disable-component-update"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--aurora", default="target/release/aurora")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--hovers", type=int, default=200)
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp()) / "explore.html"
    t = time.perf_counter()
    said = subprocess.run([args.aurora, "explore", args.run, "--out", str(out)], check=True,
                          capture_output=True, text=True).stdout.strip()
    write_s = time.perf_counter() - t
    size = out.stat().st_size
    print(said)
    print(f"write: {write_s:.2f} s; file {size / 1e6:.1f} MB")
    ready, unpacked, handler, round_trip, member = [], [], [], [], []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=FLAGS)
        for _ in range(args.repeats):
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(out.as_uri())
            page.wait_for_function("window.explorer && window.explorer.ready")
            page.wait_for_function("explorer.timing.unpacked_ms !== undefined")
            timing = page.evaluate("explorer.timing")
            ready.append(timing["ready_ms"])
            unpacked.append(timing["unpacked_ms"])
            n = int(page.get_attribute("#gt-scatter", "data-count"))
            step = max(1, n // args.hovers)
            for i in range(0, n, step):
                x, y = page.evaluate(f"explorer.pixelOf('gt', {i})")
                t = time.perf_counter()
                page.mouse.move(x, y)
                round_trip.append(1e3 * (time.perf_counter() - t))
                handler.append(page.evaluate("explorer.timing.hover_ms"))
            t = time.perf_counter()
            page.evaluate("explorer.showMember(0)")
            member.append(1e3 * (time.perf_counter() - t))
            assert not errors, errors
            page.close()
        version = browser.version
        browser.close()
    med = statistics.median
    rows = int(said.split(" archive rows")[0].split(", ")[-1])
    print(f"chromium {version}, {args.repeats} loads, {len(handler)} hovers")
    print(f"ready (drawn, hooks live): median {med(ready):.0f} ms, max {max(ready):.0f} ms")
    print(f"trajectories unpacked: median {med(unpacked):.0f} ms")
    print(f"hover handler: median {med(handler):.2f} ms, max {max(handler):.2f} ms; "
          f"mouse move round trip: median {med(round_trip):.1f} ms, max {max(round_trip):.1f} ms")
    print(f"member story (showMember, round trip): median {med(member):.0f} ms")
    print(f"per archive row: {size / rows:.0f} bytes")
    ok = med(ready) < 2000 and max(handler) < 50 and size < 30e6
    print("targets met" if ok else "targets NOT met")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
