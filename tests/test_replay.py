"""`wmr-mj replay`: rerun's web viewer on loopback, checked in a real headless browser; nothing
left running after Ctrl-C or SIGTERM; the native viewer refused with one line where there is no
display."""

from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from browser import Browser, find_chromium

from wmr_mj.cli import main

URL = re.compile(r"at (http://127\.0\.0\.1:\d+/\?url=\S+)")


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "r"
    assert main(["run", "--plant", "analytic", "--duration", "1", "--out", str(out)]) == 0
    return out / "run.rrd"


def _group_members(pgid: int) -> list[int]:
    members = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and fields[0] != "Z":
                members.append(int(entry.name))
    return members


def _children(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                kids.append(int(entry.name))
    return kids


def _listening_addresses(pid: int) -> list[str]:
    """The local addresses of the TCP sockets `pid` listens on, as /proc/net/tcp* spells them."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # 0A: LISTEN
                found.append(cols[1].split(":")[0])
    return found


def _serve(path: Path) -> tuple[subprocess.Popen, str, int]:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.Popen([sys.executable, "-m", "wmr_mj.cli", "replay", "--web", "--port",
                             "0", str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    m = URL.search(line)
    assert m, (line, proc.stderr.read() if proc.poll() is not None else "")
    kids = _children(proc.pid)
    assert len(kids) == 1, kids  # the rerun executable itself, not a wrapper
    return proc, m.group(1), kids[0]


def _stopped_cleanly(proc: subprocess.Popen, viewer: int) -> None:
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert _group_members(viewer) == []  # the viewer and anything it started are gone


def _drawn(png: bytes) -> tuple[float, float]:
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).reshape(-1, 3).astype(int)
    coloured = float(np.mean(rgb.max(axis=1) - rgb.min(axis=1) > 60))
    return float(rgb.std(axis=0).mean()), coloured


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_web_viewer_shows_the_recording_in_a_real_browser_and_sigterm_leaves_nothing(
        recording, tmp_path):
    exe = find_chromium()
    if exe is None:
        pytest.skip("no chromium on PATH (Debian: apt-get install chromium; .ci/run installs it)")
    proc, url, viewer = _serve(recording)
    browser = None
    try:
        assert all(a == "0100007F" for a in _listening_addresses(viewer))  # 127.0.0.1 only
        assert len(_listening_addresses(viewer)) == 2  # the page and the recording's proxy
        browser = Browser(exe)
        browser.call("Network.enable")
        browser.call("Page.navigate", url=url)
        proxy = re.search(r"url=rerun%2Bhttp%3A%2F%2F127\.0\.0\.1%3A(\d+)", url).group(1)
        size = recording.stat().st_size
        received = 0
        deadline = time.monotonic() + 120  # the viewer is 40 MB of WebAssembly, software-drawn
        while time.monotonic() < deadline:
            browser.pump(2)
            urls = {e["params"]["requestId"]: e["params"]["request"]["url"]
                    for e in browser.events if e["method"] == "Network.requestWillBeSent"}
            received = sum(e["params"]["dataLength"] for e in browser.events
                           if e["method"] == "Network.dataReceived"
                           and f"127.0.0.1:{proxy}/" in urls.get(e["params"]["requestId"], ""))
            if received > size / 4:
                break
        # The recording streamed to the page: its chunks travel re-encoded, not as the file.
        assert received > size / 4, (received, size)
        browser.pump(3)  # let it draw
        png = browser.screenshot()
        (tmp_path / "viewer.png").write_bytes(png)
        spread, coloured = _drawn(png)
        # A loading or empty viewer is flat grey; the recording's plots are coloured lines.
        assert spread > 15 and coloured > 0.002, (spread, coloured, tmp_path / "viewer.png")
    finally:
        if browser is not None:
            browser.close()
        proc.send_signal(signal.SIGTERM)
    _stopped_cleanly(proc, viewer)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_stops_the_web_viewer_and_leaves_nothing(recording):
    proc, _, viewer = _serve(recording)
    proc.send_signal(signal.SIGINT)
    _stopped_cleanly(proc, viewer)


def test_no_display_is_one_line_suggesting_web(recording, monkeypatch, capsys):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["replay", str(recording)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no display" in err[0] and "--web" in err[0]


def test_port_is_bounded_and_only_with_web(recording, capsys):
    with pytest.raises(SystemExit) as e:
        main(["replay", "--web", "--port", "70000", str(recording)])
    assert e.value.code == 2
    assert main(["replay", "--port", "9999", str(recording)]) == 2
    assert "only with --web" in capsys.readouterr().err
