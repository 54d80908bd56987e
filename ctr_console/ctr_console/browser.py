"""A headless operator's page on the console: Debian's chromium driven by playwright, never a browser download.

``python -m ctr_console.browser --url http://127.0.0.1:8090/ --screenshot PATH --mode ADVANCE`` opens the console
page as an operator's browser would and keeps it open, streaming the live view, until SIGTERM / SIGINT or
``--duration-s``.  With ``--screenshot`` it saves the page once the page itself has shown ``--mode`` (its mode
display, ``#mode``) for ``--hold-s`` seconds: the picture of the console during a procedure (``make demo CONSOLE=1
SCREENSHOT=docs/console.png``).  The page's CPU cost is what a surgeon's browser adds beside the suite.

Exit codes: 0 done (the screenshot taken when one was asked for); 1 the console could not be reached or the mode
never came; 2 no chromium or no playwright (the message says how to get them).  The tests' browser suite
(tests/test_console_browser.py) launches the browser through ``launch``.
"""
from __future__ import annotations

import argparse
import shutil
import signal
import sys
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
VIEWPORT = {"width": 1280, "height": 900}   # [px] the page's size in the screenshots


class BrowserMissing(RuntimeError):
    """Chromium or playwright is not installed (the message says how to install it)."""


def chromium_path() -> str:
    """The installed chromium's path; BrowserMissing when there is none."""
    found = shutil.which("chromium") or (CHROMIUM if Path(CHROMIUM).exists() else None)
    if found is None:
        raise BrowserMissing("Debian's chromium is not installed: tools/setup_env.sh installs it when run as root; "
                             "else `apt-get install chromium`")
    return found


def launch():
    """(playwright, browser): headless chromium through playwright's sync API; the caller closes both
    (``browser.close()``, ``pw.stop()``).  BrowserMissing without chromium or playwright."""
    path = chromium_path()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise BrowserMissing("playwright is not installed: run tools/setup_env.sh (requirements.lock pins it)") \
            from None
    pw = sync_playwright().start()
    try:
        return pw, pw.chromium.launch(executable_path=path, args=["--no-sandbox"])
    except Exception:
        pw.stop()
        raise


def _parse(argv):
    p = argparse.ArgumentParser(prog="ctr_console.browser", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--url", default="http://127.0.0.1:8090/", help="the console's page")
    p.add_argument("--screenshot", type=Path, help="save the page here (PNG) once it shows --mode for --hold-s")
    p.add_argument("--mode", default="ADVANCE", help="the mode the page must show before the screenshot")
    p.add_argument("--hold-s", type=float, default=3.0, help="[s] the mode shown this long first")
    p.add_argument("--connect-timeout-s", type=float, default=60.0, help="[s] to reach the console's page")
    p.add_argument("--duration-s", type=float, default=0.0, help="[s] close the page after this (0: on SIGTERM)")
    return p.parse_args(argv)


def main(argv=None) -> int:
    a = _parse(sys.argv[1:] if argv is None else argv)
    stop = {"now": False}

    def on_signal(signum, _frame):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        pw, browser = launch()
    except BrowserMissing as exc:
        print(f"[browser] {exc}", file=sys.stderr, flush=True)
        return 2
    code = 0
    try:
        page = browser.new_page(viewport=VIEWPORT)
        t0 = time.monotonic()
        while True:
            try:
                page.goto(a.url, timeout=5000)
                break
            except Exception as exc:  # noqa: BLE001 - the console not yet serving: try again until the timeout
                if stop["now"] or time.monotonic() - t0 > a.connect_timeout_s:
                    print(f"[browser] the console at {a.url} did not answer: {exc}", file=sys.stderr, flush=True)
                    return 1
                page.wait_for_timeout(500)
        print(f"[browser] page open at {a.url}", flush=True)
        shot, since = a.screenshot, None
        end = time.monotonic() + a.duration_s if a.duration_s > 0 else float("inf")
        while not stop["now"] and time.monotonic() < end:
            page.wait_for_timeout(200)
            if shot is None:
                continue
            shown = page.locator("#mode").inner_text()
            since = (since or time.monotonic()) if shown == a.mode else None
            if since is not None and time.monotonic() - since >= a.hold_s:
                page.screenshot(path=str(shot))
                frames = page.locator("#view").get_attribute("data-frames")
                print(f"[browser] screenshot {shot}: the page in {a.mode} for {a.hold_s:g} s, {frames} frames "
                      "shown so far", flush=True)
                shot = None
        if shot is not None:
            print(f"[browser] no screenshot: the page never showed {a.mode} for {a.hold_s:g} s", file=sys.stderr,
                  flush=True)
            code = 1
        frames = page.locator("#view").get_attribute("data-frames")
        print(f"[browser] closing the page after {frames} frames", flush=True)
    finally:
        browser.close()
        pw.stop()
    return code


if __name__ == "__main__":
    sys.exit(main())
