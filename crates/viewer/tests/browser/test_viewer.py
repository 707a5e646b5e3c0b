"""The viewer in a real browser: Playwright drives Debian's chromium headless against
`sortfirst view`, started here on a generated phantom (and, for the benchmark, on the MRI head
of SORTFIRST_TEST_DATA). SORTFIRST_BIN names the binary (default: target/debug/sortfirst).

The still on the page must equal `sortfirst render` of the same camera, transfer function and
size byte for byte; dragging gives reduced interactive frames and its release one full-size
still; a preset change changes the image; the partition overlay toggles; shadows toggle; the screenshot
downloads. The benchmark prints interactive frames per second, request-to-display latency and
the still's time (1 and 4 units, 1024² canvas) beside their targets (10 frames per second, a
still within 400 ms); as every benchmark here it reports, it does not fail on a slow machine.
"""

import json
import os
import re
import statistics
import subprocess
import time
from pathlib import Path

import pytest
from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parents[4]
BIN = os.environ.get("SORTFIRST_BIN", str(ROOT / "target" / "debug" / "sortfirst"))
CHROMIUM = os.environ.get("SORTFIRST_CHROMIUM", "/usr/bin/chromium")
SIDEBAR = 320  # the page's side panel, in CSS pixels


class Viewer:
    """`sortfirst view ARGS` on a free port; its URL from what it prints."""

    def __init__(self, *args):
        self.proc = subprocess.Popen([BIN, "view", "--port", "0", *args], stdout=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        match = re.search(r"open (http://\S+)", line)
        assert match, f"no URL in {line!r}"
        self.url = match.group(1)

    def close(self):
        self.proc.terminate()
        self.proc.wait(timeout=30)


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


@pytest.fixture(scope="module")
def phantom(tmp_path_factory):
    d = tmp_path_factory.mktemp("viewer")
    vol = d / "phantom.nrrd"
    subprocess.run([BIN, "generate", "shepp-logan", "--dims", "96,96,80", "-o", str(vol)], check=True, capture_output=True)
    return vol


def wait_stills(page, n, timeout=60000):
    page.wait_for_function(f"window.sortfirstViewer && window.sortfirstViewer.stills >= {n}", timeout=timeout)


def settle(page, timeout=60000):
    """Waits until the still of the newest request is drawn and nothing is pending."""
    page.wait_for_timeout(200)  # past the page's 150 ms still timer
    page.wait_for_function("window.sortfirstViewer.settled()", timeout=timeout)


def screenshot_bytes(page):
    with page.expect_download() as dl:
        page.click("#screenshot")
    return Path(dl.value.path()).read_bytes()


def drag(page, steps=12, dx=8, dy=3):
    box = page.locator("#view").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    for i in range(steps):
        page.mouse.move(x + (i + 1) * dx, y + (i + 1) * dy)
        page.wait_for_timeout(30)
    return x + steps * dx, y + steps * dy


def test_the_page_shows_the_still_of_render_and_interacts(browser, phantom, tmp_path):
    v = Viewer(str(phantom), "--tf", "ct-bone", "--units", "3")
    try:
        page = browser.new_page(viewport={"width": SIDEBAR + 300, "height": 240})
        page.goto(v.url)
        settle(page)
        state = page.evaluate("window.sortfirstViewer")
        last, camera = state["last"], state["camera"]
        assert last["quality"] == "still" and (last["width"], last["height"]) == (300, 240)
        # The still equals `sortfirst render` of the same camera, transfer function and size.
        still = screenshot_bytes(page)
        cam = tmp_path / "cam.json"
        cam.write_text(json.dumps(camera))
        out = tmp_path / "cli.png"
        subprocess.run(
            [BIN, "render", str(phantom), "--tf", "ct-bone", "--camera", str(cam), "--size", "300x240", "-o", str(out)],
            check=True, capture_output=True,
        )
        assert still == out.read_bytes(), "the page's still differs from `sortfirst render`"

        # A drag: reduced interactive frames, then one full-size still after the release.
        frames_before = state["frames"]
        end = drag(page)
        page.wait_for_function(
            f"window.sortfirstViewer.frames > {frames_before} && window.sortfirstViewer.last.quality === 'interactive'"
        )
        inter = page.evaluate("window.sortfirstViewer.last")
        assert inter["width"] < 300 and inter["height"] < 240, inter
        page.mouse.up()
        settle(page)
        after = page.evaluate("window.sortfirstViewer")
        assert after["last"]["quality"] == "still" and after["last"]["width"] == 300
        assert after["camera"] != camera, "the drag moved the camera"
        moved = screenshot_bytes(page)
        assert moved != still

        # Another preset: another image.
        page.select_option("#preset", "ct-skin")
        settle(page)
        assert screenshot_bytes(page) != moved

        # The partition overlay toggles.
        drawn = "(() => { const c = document.getElementById('overlay'); const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let n = 0; for (let i = 3; i < d.length; i += 4) n += d[i] > 0; return n; })()"
        assert page.evaluate(drawn) == 0
        page.check("#partition")
        assert page.evaluate(drawn) > 100
        page.uncheck("#partition")
        assert page.evaluate(drawn) == 0

        # The transfer-function editor: a node added on the histogram changes the image.
        before = screenshot_bytes(page)
        hist = page.locator("#hist")
        box = hist.bounding_box()
        # An opaque node at a tenth of the value range, where the phantom's inner ellipses lie.
        hist.dblclick(position={"x": box["width"] * 0.1, "y": box["height"] * 0.1})
        settle(page)
        assert page.evaluate("document.getElementById('preset').value") == "__file"
        assert screenshot_bytes(page) != before

        # The crop box and the clip plane cut the picture.
        before = screenshot_bytes(page)
        page.locator("#cropx1").fill("0.5")
        settle(page)
        cropped = screenshot_bytes(page)
        assert cropped != before
        page.check("#clip")
        settle(page)
        clipped = screenshot_bytes(page)
        assert clipped != cropped

        # Shadows (of the clipped volume): another image; off again, the clipped image again.
        page.check("#shadows")
        settle(page)
        assert screenshot_bytes(page) != clipped
        page.uncheck("#shadows")
        settle(page)
        assert screenshot_bytes(page) == clipped
        assert page.evaluate("window.sortfirstViewer.errors") == []
    finally:
        v.close()


def head():
    data = os.environ.get("SORTFIRST_TEST_DATA")
    path = Path(data) / "mni152_t1_1mm.nii.gz" if data else None
    return path if path and path.exists() else None


@pytest.mark.skipif(head() is None, reason="SORTFIRST_TEST_DATA does not hold the MRI head")
@pytest.mark.parametrize("units", [1, 4])
def test_benchmark_interactive_rate_latency_and_still_on_the_head(browser, units):
    args = [str(head()), "--tf", "grey-ramp"] + (["--units", str(units)] if units > 1 else [])
    v = Viewer(*args)
    try:
        page = browser.new_page(viewport={"width": SIDEBAR + 1024, "height": 1024})
        page.goto(v.url)
        wait_stills(page, 1, timeout=120000)
        # Stills: three, each after a small orbit step with input stopped.
        still_ms, still_split = [], []
        for _ in range(3):
            n = page.evaluate("window.sortfirstViewer.stills")
            drag(page, steps=1)
            page.mouse.up()
            wait_stills(page, n + 1, timeout=120000)
            page.wait_for_timeout(100)
            lat = page.evaluate("window.sortfirstViewer.latencies")
            still_ms.append([l for l in lat if l["quality"] == "still"][-1]["ms"])
            last = page.evaluate("window.sortfirstViewer.last")
            still_split.append((last["render_ms"], last["encode_ms"]))
        # Interaction: a 3-second drag at 60 events per second.
        box = page.locator("#view").bounding_box()
        x, y = box["x"] + 512, box["y"] + 512
        page.mouse.move(x, y)
        page.mouse.down()
        start = page.evaluate("performance.now()")
        t0 = time.time()
        i = 0
        while time.time() - t0 < 3.0:
            i += 1
            page.mouse.move(x + (i % 200) * 2, y + (i % 50))
            page.wait_for_timeout(16)
        end = page.evaluate("performance.now()")
        page.mouse.up()
        lat = page.evaluate("window.sortfirstViewer.latencies")
        inter = [l for l in lat if l["quality"] == "interactive" and start <= l["at"] <= end]
        fps = len(inter) / ((end - start) / 1000)
        latency = statistics.median(l["ms"] for l in inter) if inter else float("inf")
        size = page.evaluate("window.sortfirstViewer.last")
        print(
            f"\nviewer benchmark, MRI head, {units} unit(s), 1024x1024 canvas, {os.cpu_count()} cores: "
            f"{fps:.1f} interactive frames/s, median request-to-display {latency:.0f} ms, "
            f"stills {', '.join(f'{s:.0f}' for s in still_ms)} ms (median {statistics.median(still_ms):.0f} ms; "
            f"rendered in {', '.join(f'{r:.0f}' for r, _ in still_split)} ms, PNG in {', '.join(f'{e:.0f}' for _, e in still_split)} ms), "
            f"interactive frames {size['width']}x{size['height']}; targets: 10 frames/s, still 400 ms"
        )
        report = os.environ.get("SORTFIRST_VIEWER_REPORT")
        if report:
            with open(report, "a") as f:
                f.write(json.dumps({"units": units, "fps": fps, "latency_ms": latency, "still_ms": still_ms,
                                    "still_render_encode_ms": still_split, "interactive_size": [size["width"], size["height"]],
                                    "cores": os.cpu_count()}) + "\n")
        assert inter, "interactive frames arrived while dragging"
        assert len(still_ms) == 3
    finally:
        v.close()
