"""`camnet view RUN --web`: a finished recording is served as a file, not
as a live stream (issue 18, finding 4): the web viewer is given an http://
URL of the .rrd, served on 127.0.0.1 with the CORS header the viewer needs,
and nothing else of the run folder."""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from urllib.parse import parse_qs, urlparse

import pytest

from camnet.runtime.bus import loopback_port_free

pytestmark = pytest.mark.integration


def test_view_serves_the_recording_as_a_file(tmp_path):
    run_dir = tmp_path / "20260101-000000-done"
    (run_dir / "logs").mkdir(parents=True)
    (run_dir / "run.json").write_text(json.dumps({"run_id": run_dir.name, "mode": "sim"}))
    (run_dir / "config.toml").write_text('scenario = "coverage"\n')
    recording = os.urandom(50_000)
    (run_dir / "recording.rrd").write_bytes(recording)
    cmd = [sys.executable, "-m", "camnet", "view", run_dir.name, "--web", "--runs-dir", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        lines: queue.Queue[str] = queue.Queue()  # read on a thread: the wait never blocks past its deadline
        threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
        url = None
        deadline = time.monotonic() + 30
        while url is None and time.monotonic() < deadline:
            try:
                m = re.search(r"open (http://127\.0\.0\.1:\d+/\S+)", lines.get(timeout=1.0))
            except queue.Empty:
                continue
            url = m.group(1) if m else None
        assert url is not None, "camnet view printed no URL"
        source = parse_qs(urlparse(url).query)["url"][0]
        assert source.startswith("http://127.0.0.1:") and source.endswith("/recording.rrd"), source
        with urllib.request.urlopen(source, timeout=10) as answer:
            assert answer.read() == recording and answer.headers["Access-Control-Allow-Origin"] == "*"
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(source.replace("recording.rrd", "config.toml"), timeout=10)
        web_port = urlparse(url).port
        deadline = time.monotonic() + 20
        while loopback_port_free(web_port) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not loopback_port_free(web_port), "the web viewer listens"
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)
    assert proc.returncode == 0
    assert loopback_port_free(web_port) and loopback_port_free(urlparse(source).port), "both servers stopped"
