"""The recorded run as a person sees it: `camnet view --web` in headless
Chromium (Debian's, driven by Playwright), WebGL renderer.

Skipped with a message where Chromium or Playwright is missing; `make test`
installs Debian's chromium where it can. The screenshot stays in the run
folder as viewer.png.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from camnet.browser import CHROMIUM, CHROMIUM_ARGS, VIEWPORT, colour_pixels, served, settle
from camnet.registry import load_config
from camnet.runtime.recorder import robot_color
from camnet.scenarios.coverage.recorder import H_LINE, Q_OUTLINE
from camnet.sim import run_sim

pytestmark = pytest.mark.slow


def require_browser():
    if not (os.path.exists(CHROMIUM) or shutil.which("chromium")):
        pytest.skip(f"no Chromium at {CHROMIUM}: `apt-get install chromium` to run the browser test "
                    "(make test installs it where it can)")
    return pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")


def rrd_contents(path: Path) -> dict[str, int]:
    """Rows per entity in a recording's data store."""
    rows: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def world_view(img):
    return img[40:860, : int(0.6 * img.shape[1])]  # the 3-D view, left of the right-hand column


def test_recorded_run_in_a_real_browser(tmp_path):
    playwright = require_browser()
    cfg = load_config("configs/indoor_coverage.toml", {"run.duration_s": 20.0, "events": []})
    run_dir = Path(run_sim(cfg, runs_root=tmp_path / "runs", quiet=True)["run_dir"])
    errors: list[str] = []

    def robots_drawn(img) -> bool:
        return all(colour_pixels(world_view(img), robot_color(cfg.roster, r)) > 40 for r in cfg.roster)

    with served(run_dir) as url, playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport=VIEWPORT, accept_downloads=True)
        page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
        page.on("console", lambda m: errors.append(m.text) if "panicked" in m.text.lower() else None)
        page.goto(url)
        img = settle(page, run_dir / "viewer.png", robots_drawn)

        assert not errors, errors
        body = page.inner_text("body")
        assert not re.search(r"error|panic|crash", body, re.I), body
        counts = {r: colour_pixels(world_view(img), robot_color(cfg.roster, r)) for r in cfg.roster}
        assert all(n > 40 for n in counts.values()), f"robot colours in the world view: {counts}"
        assert colour_pixels(world_view(img), Q_OUTLINE) > 150, "the outline of Q is drawn"
        cost_view = img[60:230, int(0.62 * img.shape[1]):]  # top of the right-hand column
        assert colour_pixels(cost_view, H_LINE, tol=12) > 60, "the H curve is drawn"

        # The viewer's own copy: save it from the viewer (Ctrl+S) and compare.
        # The served recording streams in after the first frame is drawn, so
        # a copy saved early may lack the last rows: saved again (at most
        # five times, 2 s apart) until it holds everything the file holds.
        expected = rrd_contents(run_dir / "recording.rrd")
        for attempt in range(5):
            saved = tmp_path / f"from_viewer_{attempt}.rrd"
            page.mouse.click(700, 450)
            page.keyboard.press("Control+s")
            with page.expect_download(timeout=30_000) as download:
                page.get_by_text("click here to download your file").click()
            download.value.save_as(saved)
            if rrd_contents(saved) == expected:
                break
            page.keyboard.press("Escape")
            page.wait_for_timeout(2000)
        browser.close()
    assert rrd_contents(saved) == expected
    assert (run_dir / "viewer.png").stat().st_size > 10_000
