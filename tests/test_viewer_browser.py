"""The viewer in a real headless browser (the system's Chromium, driven over the DevTools protocol): the
served page loads with its control panel, the 3-D view shows the bodies in their colours, and moving the
page's timeline slider moves them; the exported HTML file plays on its own, without a server.

Skipped only when no Chromium is installed (.ci/run installs Debian's ``chromium``).
"""

import base64
import colorsys
import io
import itertools
import json
import os
import shutil
import subprocess
import time
import urllib.request

import numpy as np
import pytest
from test_usd_export import make_rollout

from shapeverse_warp.colors import body_color
from shapeverse_warp.io.usd import write_usd

CHROMIUM = next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)
_NEEDS = ("the browser tests need Chromium (apt-get install chromium; none found on PATH as chromium, "
          "chromium-browser or google-chrome)" if CHROMIUM is None else f"Chromium: {CHROMIUM}")
pytest.importorskip("viser", reason=f"viser missing (pip install -e '.[viewer]'); {_NEEDS}")
websockets_sync = pytest.importorskip("websockets.sync.client", reason=f"websockets missing; {_NEEDS}")
from PIL import Image  # noqa: E402

pytestmark = pytest.mark.skipif(CHROMIUM is None, reason=f"no Chromium: {_NEEDS}")

WIDTH, HEIGHT = 1280, 800
PAGE_SECONDS = 90.0  # the longest a page may take to load and draw on a slow CPU-only runner


class Browser:
    """Headless Chromium with one page, driven over the DevTools protocol (a websocket)."""

    def __init__(self, profile):
        self.process = subprocess.Popen(
            [CHROMIUM, "--headless", "--no-sandbox", "--no-first-run", "--disable-gpu-sandbox",
             "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--remote-debugging-port=0",
             f"--user-data-dir={profile}", f"--window-size={WIDTH},{HEIGHT}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = profile / "DevToolsActivePort"
        self._wait(lambda: port_file.is_file() and len(port_file.read_text().split()) >= 2, "DevTools port")
        port = int(port_file.read_text().split()[0])
        pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list"))
        url = next(p["webSocketDebuggerUrl"] for p in pages if p["type"] == "page")
        self.socket = websockets_sync.connect(url, max_size=None, open_timeout=30)
        self._ids = itertools.count(1)
        self.call("Emulation.setDeviceMetricsOverride", width=WIDTH, height=HEIGHT, deviceScaleFactor=1,
                  mobile=False)

    def _wait(self, ready, what, seconds=PAGE_SECONDS, every=0.25):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            value = ready()
            if value:
                return value
            if self.process.poll() is not None:
                raise RuntimeError(f"chromium exited ({self.process.returncode}) while waiting for {what}")
            time.sleep(every)
        raise AssertionError(f"gave up waiting for {what} after {seconds:g} s")

    def call(self, method, **params):
        ident = next(self._ids)
        self.socket.send(json.dumps({"id": ident, "method": method, "params": params}))
        while True:
            reply = json.loads(self.socket.recv(timeout=120))
            if reply.get("id") == ident:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def evaluate(self, expression):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result.get("result", {}).get("value")

    def open(self, url):
        self.call("Page.navigate", url=url)
        self._wait(lambda: self.evaluate("document.readyState") == "complete", f"{url} to load")
        # Notifications (the client's "software WebGL" warning has an orange stripe) and the loading bar
        # are not the scene: hide them so that only the 3-D view can show the bodies' colours.
        self.evaluate("(() => { const s = document.createElement('style'); s.textContent = "
                      "'.mantine-Notifications-root, .mantine-Notification-root, [role=progressbar] "
                      "{ display: none !important; }'; document.head.appendChild(s); return true; })()")

    def screenshot(self) -> np.ndarray:
        data = self.call("Page.captureScreenshot", format="png")["data"]
        return np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB"))

    def wait_for(self, expression, what):
        return self._wait(lambda: self.evaluate(expression), what)

    def wait_for_image(self, ready, what):
        """The first screenshot for which ``ready(pixels)`` holds."""
        found = []

        def check():
            shot = self.screenshot()
            if ready(shot):
                found.append(shot)
            return bool(found)

        self._wait(check, what, every=1.0)
        return found[0]

    def key(self, key, code, key_code):
        for kind in ("keyDown", "keyUp"):
            self.call("Input.dispatchKeyEvent", type=kind, key=key, code=code, windowsVirtualKeyCode=key_code)

    def close(self):
        try:
            self.socket.close()
        finally:
            self.process.terminate()
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()


def colour_pixels(pixels: np.ndarray, rgb, hue_tol=0.04) -> int:
    """Pixels of the hue of ``rgb`` (lit and shaded, so hue, not value), saturated ones only."""
    hsv = np.asarray(Image.fromarray(pixels).convert("HSV"), dtype=np.float64) / 255.0
    hue = colorsys.rgb_to_hsv(*rgb)[0]
    distance = np.abs(hsv[..., 0] - hue)
    distance = np.minimum(distance, 1.0 - distance)
    return int(((distance < hue_tol) & (hsv[..., 1] > 0.35) & (hsv[..., 2] > 0.15)).sum())


def shows_bodies(view: np.ndarray) -> bool:
    """Not blank, and the two characters' colours (base blue, small_1 orange) both drawn over areas of bodies."""
    return (view.std() > 10.0 and colour_pixels(view, body_color("base")) > 400
            and colour_pixels(view, body_color("small_1")) > 400)


@pytest.fixture(scope="module")
def stage(tmp_path_factory):
    rollout = make_rollout(count=2, frame_count=30, seed=5)
    rollout.bodies.names[:] = ["base", "small_1"]  # their fixed colours: blue, orange
    return write_usd(rollout, tmp_path_factory.mktemp("browser") / "rollout.usdc", progress=False)


@pytest.fixture()
def browser(tmp_path):
    b = Browser(tmp_path / "profile")
    yield b
    b.close()


def test_served_viewer_shows_bodies_and_timeline_moves_them(stage, browser):
    from shapeverse_warp.viewer.app import serve
    from shapeverse_warp.viewer.data import load_stage

    data = load_stage(stage)
    server, viewer = serve(data, port=18700, verbose=False)
    try:
        browser.open(f"http://127.0.0.1:{server.get_port()}/")
        text = browser.wait_for("document.body.innerText.includes('Timeline') && "
                                "document.body.innerText.includes('Selected body') && document.body.innerText",
                                "the control panel")
        for name in data.names:
            assert name in text  # one row per body in the table
        assert "Reference ghosts" in text and "Speed" in text
        assert browser.evaluate("document.querySelectorAll('canvas').length") >= 1
        # The 3-D view: the left part of the window (the control panel floats on the right).
        def view(shot):
            return shot[20 : int(0.9 * HEIGHT), : int(0.55 * WIDTH)]

        first = view(browser.wait_for_image(lambda s: shows_bodies(view(s)), "the bodies to be drawn"))
        assert viewer.scene.frame == 0
        # Move the page's own timeline slider: focus it and press End (the last frame).
        assert browser.evaluate(
            "(() => { const s = [...document.querySelectorAll('[role=slider]')]; "
            "if (!s.length) return false; s[0].focus(); return true; })()")
        browser.key("End", "End", 35)
        browser._wait(lambda: viewer.scene.frame == data.frame_count - 1, "the slider to reach the server")
        moved = view(browser.wait_for_image(
            lambda s: np.abs(view(s).astype(int) - first).max(axis=-1).__gt__(40).mean() > 0.002
            and shows_bodies(view(s)), "the bodies to move"))
        changed = np.abs(moved.astype(int) - first).max(axis=-1) > 40
        assert changed.mean() > 0.002
    finally:
        viewer.close()
        server.stop()


def test_exported_html_plays_without_a_server(stage, browser, tmp_path):
    from shapeverse_warp.viewer.app import export_html
    from shapeverse_warp.viewer.data import load_stage

    page = export_html(load_stage(stage), tmp_path / "walk.html", fps=None)
    browser.open(page.as_uri())

    def view(shot):
        return shot[20 : int(0.88 * HEIGHT)]  # above the playback bar

    first = view(browser.wait_for_image(lambda s: shows_bodies(view(s)), "the exported bodies to be drawn"))
    # The recording plays on its own (and loops): a later picture differs.
    later = view(browser.wait_for_image(
        lambda s: (np.abs(view(s).astype(int) - first).max(axis=-1) > 40).mean() > 0.002, "the playback to move"))
    assert shows_bodies(later)
    assert browser.evaluate("document.querySelectorAll('[role=slider]').length") >= 1  # the page's timeline
    assert os.path.getsize(page) > 100_000
