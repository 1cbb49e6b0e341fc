"""A replay in a real browser: `serve` a fixture run, open its replay in headless Chromium
(SwiftShader WebGL), and check through the Chrome DevTools Protocol that the WebGL canvas
draws the scene (screenshots with and without the canvas differ a lot) and that the
animation advances (two screenshots a second apart differ, and the animator's clock moves).

The DevTools client is a few lines over websocket-client (no selenium, no chromedriver).
Skipped when /usr/bin/chromium is not installed."""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import signal
import subprocess
import time
import urllib.request

import numpy as np
import pytest

from viz_fixtures import synthetic_run, write_run_folder

CHROMIUM = "/usr/bin/chromium"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"{CHROMIUM} is not installed"),
]


class DevTools:
    """Minimal Chrome DevTools Protocol client: JSON commands over one websocket
    (websocket-client does the RFC 6455 framing)."""

    def __init__(self, websocket_url: str, timeout: float = 30.0):
        import websocket

        self.socket = websocket.create_connection(websocket_url, timeout=timeout,
                                                  suppress_origin=True)
        self.next_id = 0

    def call(self, method: str, **params):
        self.next_id += 1
        ident = self.next_id
        self.socket.send(json.dumps({"id": ident, "method": method, "params": params}))
        while True:
            reply = json.loads(self.socket.recv())
            if reply.get("id") == ident:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=np.int16)

    def close(self) -> None:
        self.socket.close()


@pytest.fixture
def chromium(tmp_path):
    profile = tmp_path / "profile"
    process = subprocess.Popen(
        [CHROMIUM, "--headless", "--no-sandbox", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--disable-background-networking",
         "--disable-component-update", "--no-first-run", "--disable-sync",
         "--disable-extensions", "--mute-audio", "--no-default-browser-check",
         f"--user-data-dir={profile}", "--remote-debugging-port=0",
         "--window-size=900,700", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        active = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not (active.exists() and len(active.read_text().split()) >= 2):
            if process.poll() is not None or time.monotonic() > deadline:
                pytest.fail("headless Chromium did not start its DevTools endpoint")
            time.sleep(0.05)
        port = int(active.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as reply:
            pages = [t for t in json.load(reply) if t["type"] == "page"]
        tools = DevTools(pages[0]["webSocketDebuggerUrl"])
        yield tools
        tools.close()
    finally:
        # Chromium's helper processes share its process group (its own session): stop them all.
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        deadline = time.monotonic() + 5  # wait for the helpers too, then make sure
        while time.monotonic() < deadline:
            try:
                os.killpg(process.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)
        else:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
        process.wait()


def test_replay_renders_and_animates_in_headless_chromium(tmp_path, chromium):
    from adaptive_tracking.viz.server import start_server
    from adaptive_tracking.viz.replay import side_by_side

    started = time.monotonic()
    runs = side_by_side([
        synthetic_run("space_robot_2link", "ABTTC", duration=6.0, dt=5e-3, amplitude=0.8),
        synthetic_run("space_robot_2link", "AJAC", duration=6.0, dt=5e-3, amplitude=0.6,
                      frequency=0.35),
    ])
    write_run_folder(tmp_path / "runs" / "case1", runs)
    server, thread = start_server(tmp_path / "runs", port=0)
    try:
        chromium.call("Page.enable")
        chromium.call("Page.navigate", url=server.url + "case1/replay.html")
        deadline = time.monotonic() + 60
        while chromium.evaluate("window.replayReady === true") is not True:
            error = chromium.evaluate("window.replayError || null")
            assert error is None, error
            assert time.monotonic() < deadline, "the replay did not finish loading"
            time.sleep(0.1)
        assert chromium.evaluate("window.replayCommandCount") > 20
        assert chromium.evaluate("viewer.animator.actions.length") == 8  # 2 x (3 bodies + marker)
        assert chromium.evaluate("viewer.animator.duration") == pytest.approx(6.0, abs=1e-3)
        time.sleep(0.5)  # let a few frames render
        assert chromium.evaluate("!!viewer.renderer.getContext()")
        assert chromium.evaluate("viewer.renderer.info.render.triangles") > 100

        first = chromium.screenshot()
        clock_first = chromium.evaluate("viewer.animator.time")
        time.sleep(1.0)
        second = chromium.screenshot()
        clock_second = chromium.evaluate("viewer.animator.time")
        chromium.evaluate("document.querySelector('canvas').style.visibility = 'hidden'; 1")
        time.sleep(0.2)
        without_canvas = chromium.screenshot()

        # The canvas draws something: many pixels change when it is hidden.
        drawn = np.any(np.abs(first - without_canvas) > 30, axis=2)
        assert drawn.mean() > 0.01, f"only {drawn.mean():.4f} of the pixels come from WebGL"
        assert first.std() > 10  # not a blank screenshot
        # The animation advances: the robots moved between the two screenshots.
        moved = np.any(np.abs(first - second) > 30, axis=2)
        assert moved.sum() > 200, f"only {moved.sum()} pixels changed in 1 s"
        assert clock_second > clock_first
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)
    print(f"browser test body took {time.monotonic() - started:.1f} s")
