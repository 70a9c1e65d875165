"""Makes docs/viewer.png, the README's picture of a run in the Rerun viewer:
the indoor scenario in `camnet sim`, served by `camnet view --web`, shot in
headless Chromium. Run: .venv/bin/python docs/screenshot.py"""

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from playwright.sync_api import sync_playwright  # noqa: E402

from camnet.browser import CHROMIUM, CHROMIUM_ARGS, VIEWPORT, colour_pixels, served, settle  # noqa: E402
from camnet.config import load_config  # noqa: E402
from camnet.recorder import Q_OUTLINE  # noqa: E402
from camnet.simrun import run_sim  # noqa: E402


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = load_config(ROOT / "configs" / "indoor_coverage.toml")
        run_dir = Path(run_sim(cfg, runs_root=Path(tmp), quiet=True)["run_dir"])
        with served(run_dir) as url, sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(url)
            settle(page, ROOT / "docs" / "viewer.png", lambda img: colour_pixels(img, Q_OUTLINE) > 150)
            browser.close()
    print(ROOT / "docs" / "viewer.png")


if __name__ == "__main__":
    main()
