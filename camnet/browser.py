"""Looking at a recording the way a person does: `camnet view --web` in
headless Chromium (Debian's /usr/bin/chromium, driven by Playwright).

Used by the real-browser test and by docs/screenshot.py. The viewer is told
to use WebGL (`renderer=webgl`): in a headless browser WebGPU falls back to a
software adapter that crashes the viewer.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    # this machine's network is closed: no background fetches
    "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
]
VIEWPORT = {"width": 1400, "height": 900}


@contextmanager
def served(run_dir: Path) -> Iterator[str]:
    """`camnet view RUN --web` as a subprocess; yields the URL it prints."""
    server = subprocess.Popen(
        [sys.executable, "-m", "camnet", "view", run_dir.name, "--web", "--runs-dir", str(run_dir.parent)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )
    try:
        url = None
        deadline = time.monotonic() + 20
        while url is None and time.monotonic() < deadline and server.stdout is not None:
            m = re.search(r"open (http://127\.0\.0\.1:\d+/\S+)", server.stdout.readline())
            url = m.group(1) if m else None
        if url is None:
            raise RuntimeError("camnet view printed no URL")
        yield url + "&renderer=webgl"
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)


def read_png(path: Path) -> np.ndarray:
    import matplotlib.image

    return (matplotlib.image.imread(str(path)) * 255).astype(np.uint8)


def colour_pixels(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 30) -> int:
    """How many pixels are within `tol` of `rgb` in every channel."""
    return int(np.all(np.abs(img[..., :3].astype(int) - np.array(rgb)) <= tol, axis=-1).sum())


SHOT_TIMEOUT_MS = 60_000  # one screenshot; software WebGL on a loaded machine took over Playwright's 30 s in CI


def settle(page: Any, shot: Path, ready: Callable[[np.ndarray], bool], timeout_s: float = 180.0) -> np.ndarray:
    """Screenshot every 2 s until `ready(image)` holds and the picture has
    stopped changing (the viewer has taken in the whole recording). A
    screenshot that times out is tried again while the deadline allows."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    img, previous = None, None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        time.sleep(2.0)
        left_ms = (deadline - time.monotonic()) * 1000
        try:
            page.screenshot(path=str(shot), timeout=max(1000.0, min(SHOT_TIMEOUT_MS, left_ms)))
        except PlaywrightTimeout:
            continue
        img = read_png(shot)
        if ready(img) and previous is not None and np.array_equal(img, previous):
            break
        previous = img
    if img is None:
        raise RuntimeError("no screenshot was taken")
    return img
