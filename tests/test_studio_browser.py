"""End to end in a real headless Chromium: open the studio, drag a smear, see the trough in the next frames.

Needs Debian's ``chromium`` and the Python ``playwright`` package (driving that browser through
``executable_path``; no browser download); skipped with the reason when either is missing.
"""

import os
import shutil

import numpy as np
import pytest

sync_api = pytest.importorskip("playwright.sync_api", reason="needs the playwright package (pip install playwright)")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    pytest.skip("needs Debian's chromium (apt-get install chromium)", allow_module_level=True)

from sandwarp.studio.scene import sand_layer  # noqa: E402
from sandwarp.studio.server import StudioServer  # noqa: E402
from sandwarp.studio.session import Session  # noqa: E402

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def canvas_pixels(page) -> np.ndarray:
    """(h, w) mean brightness of the canvas as the page shows it, 0–255."""
    data = page.evaluate("""() => {
        const c = document.getElementById('view');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height);
        return {w: c.width, h: c.height, px: Array.from(d.data)};
    }""")
    rgba = np.asarray(data["px"], np.float64).reshape(data["h"], data["w"], 4)
    return rgba[..., :3].mean(axis=2)


def test_dragging_a_smear_leaves_a_trough_in_the_streamed_frames(tmp_path):
    sand = sand_layer((24, 32), budget=1600, canvas_width=0.16, thickness=0.006)
    session = Session(sand, tmp_path / "studio", view_size=(48, 64))
    with StudioServer(session=session) as studio, sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 800})
            page.goto(f"http://127.0.0.1:{studio.port}/")
            page.wait_for_function("() => window.studio.hello && window.studio.frames > 2", timeout=60_000)
            start = page.evaluate("window.studio.status.time")
            page.wait_for_function("(t) => window.studio.status.time > t", arg=start, timeout=60_000)
            before = canvas_pixels(page)
            box = page.locator("#view").bounding_box()
            y = box["y"] + box["height"] * 0.5  # picture row 12 of 24
            x0, x1 = box["x"] + box["width"] * 0.15, box["x"] + box["width"] * 0.85
            page.mouse.move(x0, y)
            page.mouse.down()
            page.mouse.move(x1, y, steps=25)
            page.mouse.up()
            page.wait_for_function("() => window.studio.status.actions >= 3", timeout=60_000)
            t_drag = page.evaluate("window.studio.status.time")
            page.wait_for_function("(t) => window.studio.status.time > t + 0.1", arg=t_drag, timeout=120_000)
            after = canvas_pixels(page)
            assert not page.evaluate("window.studio.errors")
        finally:
            browser.close()
    h, w = before.shape
    along = (slice(int(0.45 * h), int(0.55 * h) + 1), slice(int(0.3 * w), int(0.7 * w)))
    far = (slice(0, int(0.1 * h)), slice(int(0.3 * w), int(0.7 * w)))
    # the light table shows through the trough: 26–46 grey levels brighter on the 2-core CPU, as fast as
    # the hand's ticks play the drag out in the sand's time (the real-time pointer samples a tick takes)
    gained = after[along].mean() - before[along].mean()
    assert gained > 15.0, (before[along].mean(), after[along].mean())
    assert abs(after[far].mean() - before[far].mean()) < 0.25 * gained  # far from the drag: much the same
    assert os.path.isfile(session.files["start.npz"])
