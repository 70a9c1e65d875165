"""Makes docs/viewer.png, the README's picture of a run in the Rerun viewer:
the indoor scenario in `camnet sim`, served by `camnet view --web`, shot in
headless Chromium. Run: .venv/bin/python docs/screenshot.py

With `tracking`: docs/experiments/tracking-team-rerun.png, the three
trackers of configs/tracking_team.toml (30 s of it) in the same way; with
`stereo`: docs/experiments/stereo-team-rerun.png, the three cameras of
configs/stereo_team.toml."""

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from playwright.sync_api import sync_playwright  # noqa: E402

from camnet.browser import CHROMIUM, CHROMIUM_ARGS, VIEWPORT, colour_pixels, served, settle  # noqa: E402
from camnet.registry import load_config  # noqa: E402
from camnet.runtime.recorder import Q_OUTLINE  # noqa: E402
from camnet.sim import run_sim  # noqa: E402


def main(which: str = "coverage") -> None:
    with tempfile.TemporaryDirectory() as tmp:
        if which in ("tracking", "stereo"):
            from camnet.runtime.recorder import PALETTE

            name, overrides = ("tracking_team", {"run.duration_s": 30.0}) if which == "tracking" else \
                ("stereo_team", {})
            cfg = load_config(ROOT / "configs" / f"{name}.toml", overrides)
            run_dir = Path(run_sim(cfg, runs_root=Path(tmp), quiet=True)["run_dir"])
            out, color = ROOT / "docs" / "experiments" / f"{name.replace('_', '-')}-rerun.png", PALETTE[0]
        else:
            cfg = load_config(ROOT / "configs" / "indoor_coverage.toml")
            run_dir = Path(run_sim(cfg, runs_root=Path(tmp), quiet=True)["run_dir"])
            out, color = ROOT / "docs" / "viewer.png", Q_OUTLINE
        with served(run_dir) as url, sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(url)
            settle(page, out, lambda img: colour_pixels(img, color) > 150)
            browser.close()
    print(out)


if __name__ == "__main__":
    main(*sys.argv[1:2])
