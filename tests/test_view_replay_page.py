"""`fivebar view`: the self-contained replay page, checked as data and in a real (headless) Chromium.

The browser test drives Debian's chromium over ``--remote-debugging-pipe`` (the DevTools protocol on
file descriptors 3 and 4: no extra package, no port), and skips, saying why, when /usr/bin/chromium is
absent (`make browser` installs it). The screenshot is compared with the bag's geometry, never with a
stored image: the two base joints (known positions) calibrate pixels -> metres, and the platform
marker's pixels must then land on the bag's platform position at the slider's time.
"""
import base64
import json
import math
import os
import re
import select
import shutil
import subprocess
import tempfile
import time

import numpy as np
import pytest

from bag_synthetic import write_record_bag
from fivebar_control import mechanism as mech
from fivebar_control.cli import main as fivebar
from fivebar_control.headless import simulate
from fivebar_control.metrics import platform_positions
from fivebar_control.scenario import scenario_from_mapping
from fivebar_control.view.page import decimation, write_view
from fivebar_sim.kinematics import FiveBarKinematics

SHORT = {"name": "short", "waypoints": [[0.0, 0.15], [0.0, 0.035], [-0.025, 0.025]], "segment_duration_s": 0.4,
         "controller": "multi", "hold_s": 0.05}
MAX_FRAMES = 300
CHROMIUM = "/usr/bin/chromium"
#: The longest animation-frame interval allowed for in the page's play clock [s] (60 Hz frames, or 30 Hz
#: when headless Chromium throttles them on a loaded machine).
ANIMATION_FRAME_S = 1.0 / 30.0


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("view")
    sc = scenario_from_mapping(SHORT)
    record, _ = simulate(sc)
    write_record_bag(d / "short.mcap", record, sc)
    page = d / "short.html"
    data = write_view(d / "short.mcap", page, MAX_FRAMES)
    return sc, record, data, page


def test_decimation_keeps_every_kth_sample_and_the_last():
    assert decimation(10, 20)[0] == 1 and list(decimation(10, 20)[1]) == list(range(10))
    assert decimation(10, 4)[0] == 3 and list(decimation(10, 4)[1]) == [0, 3, 6, 9]
    assert list(decimation(11, 4)[1]) == [0, 3, 6, 9, 10]
    with pytest.raises(ValueError, match="max_frames"):
        decimation(10, 1)


def test_page_is_self_contained_and_says_how_much_it_decimated(run):
    sc, record, data, page = run
    text = page.read_text()
    assert not re.search(r"(src|href)\s*=\s*[\"'](?!data:|#)", text)      # nothing loaded from anywhere
    assert "http://" not in text and "https://" not in text
    n = len(record)
    k = math.ceil(n / MAX_FRAMES)
    assert data["samples"] == n and data["stride"] == k > 1
    assert f"factor of {k}" in text and f"of the bag's {n} samples" in text
    cols = data["columns"]
    assert all(len(v) == data["frames"] for v in cols.values())
    assert cols["sample"][-1] == n - 1 and np.all(np.diff(cols["sample"][:-1]) == k)   # to the end
    x = platform_positions(FiveBarKinematics(sc.plant_params), record.joint_position)[cols["sample"]]
    assert np.max(np.abs(np.array([cols["px"], cols["py"]]).T - x)) < 1e-7
    assert data["epsilon"] == sc.gains.epsilon and data["torque_limit_Nm"] == max(sc.plant_params.torque_limit_Nm)
    assert data["waypoints"] == [list(p) for p in SHORT["waypoints"]]
    for key in ("crossings_done", "rms_tracking_error_m", "success"):
        assert f"<th>{key}</th>" in text


def test_view_cli_refuses_a_missing_bag(tmp_path, capsys):
    assert fivebar(["view", str(tmp_path / "none.mcap"), "--out", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fivebar view: error:") and "none.mcap" in err[0]
    assert not (tmp_path / "x.html").exists()


# ---- in a real browser ----------------------------------------------------------------------------
class Chromium:
    """Headless chromium driven with the DevTools protocol over --remote-debugging-pipe."""

    def __init__(self, timeout_s: float = 30.0):
        self.profile = tempfile.mkdtemp(prefix="fivebar-chromium-")
        to_child, self._w = os.pipe()
        self._r, from_child = os.pipe()

        def child_fds():                       # the protocol's fds: 3 = commands in, 4 = answers out
            a, b = os.dup(to_child), os.dup(from_child)
            os.dup2(a, 3)
            os.dup2(b, 4)
        self.proc = subprocess.Popen(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--disable-extensions", "--hide-scrollbars", "--force-device-scale-factor=1",
             f"--user-data-dir={self.profile}", "--remote-debugging-pipe", "about:blank"],
            preexec_fn=child_fds, close_fds=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_child)
        os.close(from_child)
        self.timeout_s = timeout_s
        self.events: list[dict] = []
        self._buf = b""
        self._id = 0
        self.session = None

    def _message(self, deadline: float) -> dict:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._r], [], [], left)[0]:
                raise TimeoutError("chromium did not answer in time")
            chunk = os.read(self._r, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        return json.loads(raw)

    def send(self, method: str, **params) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if self.session and not method.startswith(("Target.", "Browser.")):
            msg["sessionId"] = self.session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + self.timeout_s
        while True:
            m = self._message(deadline)
            if m.get("id") == self._id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)

    def open(self, url: str, width: int, height: int) -> None:
        target = self.send("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.send("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Runtime", "Log", "Page", "Network"):
            self.send(f"{domain}.enable")
        self.send("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1,
                  mobile=False)
        self.send("Page.navigate", url=url)

    def js(self, expression: str):
        r = self.send("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait(self, expression: str, timeout_s: float = 10.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            value = self.js(expression)
            if value:
                return value
            time.sleep(0.05)
        raise TimeoutError(f"never true: {expression}")

    def screenshot(self) -> np.ndarray:
        import matplotlib.image
        from io import BytesIO
        png = base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])
        return np.round(matplotlib.image.imread(BytesIO(png), format="png")[:, :, :3] * 255).astype(int)

    def problems(self) -> list[str]:
        """Console errors, uncaught exceptions and error log entries so far."""
        out = []
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.exceptionThrown":
                out.append(f"exception: {p['exceptionDetails'].get('text')} {p['exceptionDetails'].get('exception')}")
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(f"console.{p['type']}: {[a.get('value') for a in p.get('args', [])]}")
            elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
                out.append(f"log: {p['entry'].get('text')}")
        return out

    def requests(self) -> list[str]:
        return [e["params"]["request"]["url"] for e in self.events if e.get("method") == "Network.requestWillBeSent"]

    def close(self) -> None:
        try:
            self.send("Browser.close")
            self.proc.wait(timeout=10)
        except (RuntimeError, TimeoutError, OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        os.close(self._w)
        os.close(self._r)
        shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture
def browser():
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(f"{CHROMIUM} is not installed (`make browser` installs Debian's chromium)")
    b = Chromium()
    yield b
    b.close()


def centroid(img: np.ndarray, hex_colour: str) -> tuple[np.ndarray, int]:
    """Mean (x, y) [px] of the pixels of exactly this colour, and their count."""
    ys, xs = np.nonzero(np.all(img == np.array([round(255 * c) for c in mech.colour_rgb(hex_colour)]), axis=2))
    return np.array([xs.mean(), ys.mean()]) if len(xs) else np.array([np.nan, np.nan]), len(xs)


def canvas_to_world(img: np.ndarray, box: dict, a: float):
    """Pixels of the mechanism canvas -> metres, calibrated on the two base joints A11 = (-a/2, 0) and
    A21 = (a/2, 0) found in the screenshot (uniform scale, y up)."""
    x0, y0 = int(box["x"]), int(box["y"])
    crop = img[y0:y0 + int(box["height"]), x0:x0 + int(box["width"])]
    ys, xs = np.nonzero(np.all(crop == np.array([round(255 * c) for c in mech.colour_rgb(mech.BASE_JOINT_COLOUR)]),
                               axis=2))
    left, right = xs < np.median(xs), xs >= np.median(xs)
    b1 = np.array([xs[left].mean(), ys[left].mean()])
    b2 = np.array([xs[right].mean(), ys[right].mean()])
    assert abs(b1[1] - b2[1]) < 0.5, (b1, b2)                       # the base is horizontal on the page
    scale = (b2[0] - b1[0]) / a                                      # px per m

    def to_world(px):
        return np.array([-a / 2 + (px[0] - b1[0]) / scale, -(px[1] - b1[1]) / scale])
    return crop, to_world, scale


def test_page_in_chromium_follows_the_slider_to_the_bags_position(run, browser, tmp_path):
    sc, record, data, page = run
    kin = FiveBarKinematics(sc.plant_params)
    x_bag = platform_positions(kin, record.joint_position)
    t_bag = record.time_s - record.time_s[0]
    browser.open(page.as_uri(), 1280, 900)
    browser.wait("document.body && document.body.dataset.ready === '1'")
    box = browser.js("(() => { const r = document.getElementById('mechanism').getBoundingClientRect();"
                     " return {x: r.x + 1, y: r.y + 1, width: r.width - 2, height: r.height - 2}; })()")  # in the border
    dt = float(t_bag[1] - t_bag[0])
    for t in (0.13, 0.41, 0.66, float(t_bag[-1])):
        browser.js(f"(() => {{ const s = document.getElementById('slider'); s.value = '{t}';"
                   " s.dispatchEvent(new Event('input', {bubbles: true})); })()")
        shown = browser.js("Object.assign({}, document.getElementById('mechanism').dataset)")
        k = int(shown["sample"])
        # the page shows the bag's sample nearest to t among the kept ones, at that sample's time and place
        assert abs(float(shown["timeS"]) - t) <= data["stride"] * dt / 2 + 1e-9, (t, shown)
        assert float(shown["timeS"]) == pytest.approx(t_bag[k], abs=1e-9)
        assert (float(shown["platformXM"]), float(shown["platformYM"])) == pytest.approx(tuple(x_bag[k]), abs=1e-6)
        # ... and draws it there: the platform marker's pixels, in metres by the base joints, are the bag's x, y
        img = browser.screenshot()
        crop, to_world, scale = canvas_to_world(img, box, sc.plant_params.actuated_joint_distance_m)
        c, count = centroid(crop, mech.PLATFORM_COLOUR)
        assert count > 50, "no platform marker on the canvas"
        assert np.linalg.norm(to_world(c) - x_bag[k]) < 1.0 / scale, (t, to_world(c), x_bag[k])
    # the locus drawn is the Type 2 locus: the distal links are aligned at its pixels
    red = np.argwhere(np.all(crop == np.array([round(255 * v) for v in mech.colour_rgb(mech.LOCUS_COLOUR)]), axis=2))
    assert len(red) > 100
    sines = []
    for py, px in red[:: max(1, len(red) // 200)]:
        x, y = to_world((px, py))
        if min(math.hypot(x - bx, y) for bx, _ in kin.base) > 0.01:
            q11, q21 = kin.inverse_kinematics(x, y)
            sines.append(abs(math.sin(kin.passive_angles(q11, q21, x, y)[2])))
    assert np.median(sines) < 0.01
    with open(tmp_path / "view.png", "wb") as f:        # for a look when the test fails
        f.write(base64.b64decode(browser.send("Page.captureScreenshot", format="png")["data"]))
    # play advances the time at the chosen speed, pause stops it
    # before the click: the page's clock starts inside the call, at the timestamp of the first animation
    # frame after it (a frame's begin time, which can precede the click by up to a frame interval)
    t_wall = time.monotonic()
    browser.js("window.fivebarView.seek(0); document.getElementById('speed').value = '0.25';"
               " document.getElementById('play').click();")
    browser.wait("parseFloat(document.getElementById('mechanism').dataset.timeS) > 0.02")
    browser.js("document.getElementById('play').click()")
    elapsed = time.monotonic() - t_wall
    paused = float(browser.js("document.getElementById('mechanism').dataset.timeS"))
    assert 0.02 < paused <= 0.25 * (elapsed + ANIMATION_FRAME_S) + data["stride"] * dt
    time.sleep(0.2)
    assert float(browser.js("document.getElementById('mechanism').dataset.timeS")) == paused
    assert browser.problems() == []
    assert set(browser.requests()) == {page.as_uri()}                  # the page loaded nothing else
