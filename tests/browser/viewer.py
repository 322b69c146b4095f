"""Render a ``.rrd`` in the real Rerun web viewer in headless Chromium and screenshot it.

Why this shape (checked on rerun-sdk 0.41 + Debian chromium):

- The web viewer's files (index.html, re_viewer.js, re_viewer_bg.wasm) are embedded in the rerun
  binary, not shipped as files; we copy them once from what ``rerun --serve-web --bind 127.0.0.1``
  serves on loopback.
- Viewer files and the ``.rrd`` come from one loopback ``http.server`` origin, so no CORS is needed.
- Every request not to 127.0.0.1 (fonts, telemetry) is aborted: the test must not need a network.
- ``window._handle`` appears when the viewer app has started; the data then needs a few seconds,
  so we screenshot until two consecutive shots are identical.

Also a script: ``python tests/browser/viewer.py FILE.rrd OUT.png`` (used for docs/images).
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import shutil
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from urllib.parse import quote, urlparse

from hopper_rl.record.rerun_recorder import free_port, stop_process, wait_for_port

CHROMIUM = os.environ.get("HOPPER_CHROMIUM", "/usr/bin/chromium")
REQUIRED_ASSETS = ("index.html", "re_viewer.js", "re_viewer_bg.wasm")
OPTIONAL_ASSETS = ("sw.js", "favicon.ico", "favicon.svg", "apple-touch-icon.png")
VIEWPORT = {"width": 1600, "height": 1000}


def wait_for_listener(port: int, timeout: float) -> None:
    if not wait_for_port(port, timeout):
        raise TimeoutError(f"nothing listening on 127.0.0.1:{port} after {timeout:.0f} s")


def copy_viewer_assets(dest: pathlib.Path) -> pathlib.Path:
    """Fetch the web viewer's static files from a loopback ``rerun --serve-web`` into ``dest``."""
    from hopper_rl.record.rerun_recorder import rerun_binary

    dest.mkdir(parents=True, exist_ok=True)
    web_port, grpc_port = free_port(), free_port()
    # The binary itself, not the `rerun` console script: the script is a wrapper with a child
    # process, and we want exactly one PID to stop.
    proc = subprocess.Popen(
        [str(rerun_binary()), "--serve-web", "--bind", "127.0.0.1",
         "--web-viewer-port", str(web_port), "--port", str(grpc_port)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        wait_for_listener(web_port, 30)
        for name in REQUIRED_ASSETS + OPTIONAL_ASSETS:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/{name}", timeout=30) as r:
                    (dest / name).write_bytes(r.read())
            except OSError:
                if name in REQUIRED_ASSETS:
                    raise
    finally:
        stop_process(proc)
    return dest


@contextlib.contextmanager
def serve_dir(root: pathlib.Path) -> Iterator[int]:
    """``python -m http.server --bind 127.0.0.1`` on a free port over ``root``; yields the port."""
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "http.server", "--bind", "127.0.0.1", "--directory", str(root), str(port)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        wait_for_listener(port, 15)
        yield port
    finally:
        stop_process(proc)


def viewer_url(port: int, rrd_name: str) -> str:
    rrd = f"http://127.0.0.1:{port}/{rrd_name}"
    # renderer=webgl: WebGPU crashed on SwiftShader; persist=0: no state carried between runs.
    return f"http://127.0.0.1:{port}/?url={quote(rrd, safe='')}&renderer=webgl&persist=0"


def screenshot_rrd(
    rrd: pathlib.Path,
    out_png: pathlib.Path,
    assets: pathlib.Path,
    *,
    settle_s: float = 4.0,
    max_wait_s: float = 300.0,
) -> dict:
    """Open ``rrd`` in the web viewer, wait until it renders stably, save ``out_png``.

    ``max_wait_s`` is a budget, not a measurement: SwiftShader renders on the CPU, so a busy machine
    slows it. Beside two CPU-bound processes on 2 cores (CI runs the default suite beside this test)
    one screenshot took ~20 s and test_browser.py's recording settled at 71 s, past the 60 s this
    once allowed.

    Returns timings and what the page did: ``started_s`` (until ``window._handle``), ``total_s``,
    ``stable`` (two identical consecutive shots), ``blocked`` (external requests aborted),
    ``errors`` (page errors).
    """
    from playwright.sync_api import sync_playwright

    t0 = time.monotonic()
    with contextlib.ExitStack() as stack:
        site = pathlib.Path(stack.enter_context(_temp_site(assets, rrd)))
        port = stack.enter_context(serve_dir(site))
        p = stack.enter_context(sync_playwright())
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            headless=True,
            args=["--no-sandbox", "--ignore-gpu-blocklist", "--enable-unsafe-swiftshader",
                  "--use-angle=swiftshader", "--disable-background-networking",
                  "--disable-component-update", "--no-first-run", "--disable-features=MediaRouter"],
        )
        stack.callback(browser.close)
        page = browser.new_page(viewport=VIEWPORT, device_scale_factor=1)
        blocked: list[str] = []
        errors: list[str] = []

        def route(r) -> None:
            if urlparse(r.request.url).hostname == "127.0.0.1":
                r.continue_()
            else:
                blocked.append(r.request.url)
                r.abort()

        page.route("**/*", route)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(viewer_url(port, rrd.name), wait_until="load", timeout=60_000)
        page.wait_for_function("() => window._handle !== undefined", timeout=60_000)
        started = time.monotonic() - t0
        time.sleep(settle_s)
        shot = page.screenshot()
        stable = False
        while time.monotonic() - t0 < max_wait_s:
            time.sleep(1.5)
            again = page.screenshot()
            if again == shot:
                stable = True
                break
            shot = again
        out_png.parent.mkdir(parents=True, exist_ok=True)
        out_png.write_bytes(shot)
    return {"started_s": started, "total_s": time.monotonic() - t0, "stable": stable,
            "blocked": blocked, "errors": errors}


@contextlib.contextmanager
def _temp_site(assets: pathlib.Path, rrd: pathlib.Path) -> Iterator[str]:
    import tempfile

    with tempfile.TemporaryDirectory(prefix="rrd_site_") as d:
        for f in assets.iterdir():
            # Hard links where possible: the wasm is ~43 MB and the copy is per screenshot.
            try:
                os.link(f, pathlib.Path(d) / f.name)
            except OSError:
                shutil.copy2(f, pathlib.Path(d) / f.name)
        shutil.copy2(rrd, pathlib.Path(d) / rrd.name)
        yield d


def main(argv: list[str]) -> int:
    import tempfile

    if len(argv) != 2:
        print("usage: python tests/browser/viewer.py FILE.rrd OUT.png", file=sys.stderr)
        return 2
    rrd, out = pathlib.Path(argv[0]), pathlib.Path(argv[1])
    with tempfile.TemporaryDirectory(prefix="rerun_assets_") as d:
        assets = copy_viewer_assets(pathlib.Path(d))
        info = screenshot_rrd(rrd, out, assets)
    print({k: v for k, v in info.items() if k != "blocked"}, f"blocked={len(info['blocked'])}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))
    raise SystemExit(main(sys.argv[1:]))
