"""``dmpc report``: the page gathers every result, and headless Chromium shows it whole (images, no console error).

The browser part drives Debian's ``chromium`` over the DevTools protocol (a
websocket on loopback; the small client is below) and opens the page from a
``file://`` URL. ``make chromium`` installs the package where apt is available;
where chromium cannot be found the browser tests skip, saying so.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import socket
import struct
import subprocess
import time
import urllib.request
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.report import MARK_HTML, gather

ROOT = Path(__file__).resolve().parents[1]


def _tiny_png(path: Path) -> None:
    """A valid 2 × 2 PNG (what an experiment's figure is, for the browser)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(1, 1))
    fig.savefig(path, dpi=20)
    plt.close(fig)


def _experiment(root: Path, name: str, table: str, figures=("a.png",)) -> Path:
    d = root / name
    d.mkdir(parents=True)
    (d / "meta.json").write_text(json.dumps({"wall_time_s": 1.25, "quick": True}))
    (d / "table.md").write_text(table)
    for f in figures:
        _tiny_png(d / f)
    return d


@pytest.fixture
def results(tmp_path) -> Path:
    """A results/ tree: two experiments, an unfinished one, a sweep, a loose figure."""
    root = tmp_path / "results"
    _experiment(root, "final_cost", "Final costs.\n\n| codec | average |\n|---|---|\n| FC | 2.00e-16 |\n",
                ("cost.png", "trajectories.png"))
    _experiment(root, "mystery", "| a | b |\n|---|---|\n| 1 | 2 |\n")
    _experiment(root, "horizon.partial-abc", "| half | done |\n|---|---|\n")
    (root / "final_cost" / "models").mkdir()
    _tiny_png(root / "final_cost" / "models" / "loss.png")
    sweep = root / "sweeps" / "capacity_loss"
    sweep.mkdir(parents=True)
    (sweep / "table.csv").write_text("network.loss.rate,seed,success,final_cost,error\n"
                                     "0.0,1,True,1e-16,\n0.3,1,False,2e-9,boom\n")
    (sweep / "spec.yaml").write_text("name: capacity_loss\ngrid:\n  network.loss.rate: [0.0, 0.3]\n")
    _tiny_png(sweep / "heatmap.png")
    _tiny_png(root / "bench.png")
    return root


def test_gather_finds_finished_results_in_paper_order(results):
    sections, loose = gather(results)
    assert [(s.kind, s.name) for s in sections] == [("experiment", "final_cost"), ("experiment", "mystery"),
                                                    ("sweep", "capacity_loss")]
    fc = sections[0]
    assert [f.name for f in fc.figures] == ["cost.png", "trajectories.png"]  # not models/
    assert "2.5709e-15" in fc.paper_md and sections[1].paper_md is None  # the paper's FC average beside ours
    sweep = sections[2]
    assert sweep.facts == {"runs": 2, "failed runs": 1, "success (final position error ≤ 1 mm)": "50.0 %"}
    assert [f.name for f in sweep.figures] == ["heatmap.png"] and [p.name for p in loose] == ["bench.png"]


def test_a_picks_table_of_codec_pick_is_a_section_and_a_lone_table_is_not(results):
    from cosim.report import PICKS_MARK

    (results / "codec_pick").mkdir()
    (results / "codec_pick" / "table.md").write_text(PICKS_MARK + "\n| network | pick |\n|---|---|\n| ideal | PCA |\n")
    (results / "notes").mkdir()
    (results / "notes" / "table.md").write_text("| mine | |\n|---|---|\n")  # no meta.json, not a picks table
    sections, _ = gather(results)
    picks = next(s for s in sections if s.name == "codec_pick")
    assert picks.table_md.startswith("| network | pick |") and picks.facts == {}
    assert "notes" not in [s.name for s in sections]


def test_report_command_writes_both_pages_and_replaces_only_its_own(results, capsys):
    assert main(["report", "--results", str(results)]) == 0
    page, twin = results / "report.html", results / "report.md"
    text = page.read_text()
    assert text.startswith(MARK_HTML) and "<table>" in text and "2.00e-16" in text and "horizon" not in text
    assert '<img src="final_cost/cost.png"' in text and '<img src="sweeps/capacity_loss/heatmap.png"' in text
    assert "![cost.png](final_cost/cost.png)" in twin.read_text()
    assert main(["report", "--results", str(results)]) == 0  # its own page: replaced
    page.write_text("my notes")
    assert main(["report", "--results", str(results)]) == 2  # a user's file: refused
    assert "report.html" in capsys.readouterr().err and page.read_text() == "my notes"
    assert main(["report", "--results", str(results / "nope")]) == 2


# -- headless Chromium over the DevTools protocol ------------------------------------------------------
class DevTools:
    """A minimal websocket client (RFC 6455, text frames) speaking the DevTools protocol to one page."""

    def __init__(self, ws_url: str):
        host_port, path = ws_url.removeprefix("ws://").split("/", 1)
        host, port = host_port.split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=30)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(f"GET /{path} HTTP/1.1\r\nHost: {host_port}\r\nUpgrade: websocket\r\n"
                          f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
                          .encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        assert head.startswith(b"HTTP/1.1 101"), head
        self.next_id, self.events = 0, []

    def _read(self, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = self.sock.recv(n - len(buf))
            assert chunk, "DevTools closed the connection"
            buf += chunk
        return buf

    def _frame(self) -> bytes:
        payload = b""
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            n = struct.unpack(">H", self._read(2))[0] if n == 126 else struct.unpack(">Q", self._read(8))[0] \
                if n == 127 else n
            payload += self._read(n)
            if b0 & 0x80:
                return payload

    def call(self, method: str, **params) -> dict:
        self.next_id += 1
        data = json.dumps({"id": self.next_id, "method": method, "params": params}).encode()
        n = len(data)
        size = bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n) if n < 65536 \
            else bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        self.sock.sendall(bytes([0x81]) + size + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(data)))
        while True:
            msg = json.loads(self._frame())
            if msg.get("id") == self.next_id:
                assert "error" not in msg, msg
                return msg["result"]
            self.events.append(msg)

    def wait_for(self, method: str, timeout_s: float = 30.0) -> None:
        end = time.monotonic() + timeout_s
        while not any(e.get("method") == method for e in self.events):
            assert time.monotonic() < end, f"no {method} within {timeout_s} s"
            self.events.append(json.loads(self._frame()))


def _chromium() -> str:
    for name in ("chromium", "chromium-browser"):
        if shutil.which(name):
            return shutil.which(name)
    pytest.skip("chromium is not installed and could not be (run `make chromium`: Debian's package via apt-get)")


@pytest.fixture
def browser(tmp_path):
    """A headless Chromium on a loopback DevTools port: the websocket of its one page."""
    profile = tmp_path / "chromium-profile"
    proc = subprocess.Popen([_chromium(), "--headless", "--no-sandbox", "--disable-gpu",
                             "--disable-background-networking", "--disable-component-update", "--disable-sync",
                             "--no-first-run", "--no-default-browser-check", f"--user-data-dir={profile}",
                             "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
                             "--window-size=1280,900", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port_file = profile / "DevToolsActivePort"
        end = time.monotonic() + 60
        while not (port_file.is_file() and port_file.read_text().count("\n") >= 1):
            assert proc.poll() is None and time.monotonic() < end, "chromium did not open its DevTools port"
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30))
        yield DevTools(next(p["webSocketDebuggerUrl"] for p in pages if p["type"] == "page"))
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def open_page(tab: DevTools, page: Path, shot: Path) -> tuple[list[str], list[str], int]:
    """Load ``page``; its broken images, console/log errors and the screenshot's width in pixels."""
    for domain in ("Page", "Runtime", "Log"):
        tab.call(f"{domain}.enable")
    tab.events.clear()
    tab.call("Page.navigate", url=page.resolve().as_uri())
    tab.wait_for("Page.loadEventFired")
    broken = tab.call("Runtime.evaluate", returnByValue=True, expression=(
        "Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)"))
    count = tab.call("Runtime.evaluate", expression="document.images.length", returnByValue=True)
    assert count["result"]["value"] > 0
    png = base64.b64decode(tab.call("Page.captureScreenshot", format="png", captureBeyondViewport=True)["data"])
    shot.write_bytes(png)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    errors = [json.dumps(e["params"])[:300] for e in tab.events
              if e.get("method") == "Runtime.exceptionThrown"
              or (e.get("method") == "Runtime.consoleAPICalled" and e["params"]["type"] in ("error", "assert"))
              or (e.get("method") == "Log.entryAdded" and e["params"]["entry"]["level"] == "error")]
    return broken["result"]["value"], errors, struct.unpack(">I", png[16:20])[0]


@pytest.mark.slow
def test_the_report_opens_in_chromium_with_every_image_and_no_console_error(results, browser, tmp_path):
    assert main(["report", "--results", str(results)]) == 0
    broken, errors, width = open_page(browser, results / "report.html", tmp_path / "report.png")
    assert broken == [] and errors == [] and width >= 1000
    # the same check on a page with a missing figure must fail: the browser sees what the file system lacks
    (results / "final_cost" / "cost.png").unlink()
    broken, errors, _ = open_page(browser, results / "report.html", tmp_path / "broken.png")
    assert [Path(b).name for b in broken] == ["cost.png"] and any("cost.png" in e for e in errors)


@pytest.mark.slow
def test_the_committed_results_report_opens_whole(browser, tmp_path):
    """The report of the repository's own results/ (copied, so the checkout is untouched)."""
    copy = tmp_path / "results"
    shutil.copytree(ROOT / "results", copy, ignore=shutil.ignore_patterns("*.db", "report.*"))
    assert main(["report", "--results", str(copy)]) == 0
    broken, errors, _ = open_page(browser, copy / "report.html", tmp_path / "committed.png")
    assert broken == [] and errors == []
