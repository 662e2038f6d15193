#!/usr/bin/env python3
"""Screenshot of the live Rerun view for the README: docs/img/view.png.

Runs a short `dsa sim --viewer web`, opens the printed URL in headless Chromium (WebGL
through SwiftShader) and saves what the browser shows, via the Chrome DevTools protocol
(a tiny stdlib WebSocket client below: no extra Python packages).

Needs Chromium: on Debian `apt-get update && apt-get install -y chromium`. No display, no
network beyond 127.0.0.1.

    python tools/screenshot.py                       # docs/img/view.png: seed 3, 40 s, 10 robots
    python tools/screenshot.py --out /tmp/v.png --duration 30 --seed 1 --wait 25

The viewer loads the whole recording from the run's gRPC server (it buffers everything), so
the picture shows the last simulated instant in the arena view and the whole run in the plots.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
    "--use-gl=swiftshader", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--hide-scrollbars", "--mute-audio",
)


class _WebSocket:
    """Just enough RFC 6455 for the DevTools protocol: text frames, client masking."""

    def __init__(self, url: str, timeout: float = 60.0) -> None:
        assert url.startswith("ws://"), url
        hostport, path = url[5:].split("/", 1)
        host, port = hostport.rsplit(":", 1)
        self.sock = socket.create_connection((host, int(port)), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           "Sec-WebSocket-Version: 13\r\n\r\n").encode())
        buf = b""
        while b"\r\n\r\n" not in buf:
            buf += self.sock.recv(4096)
        head, self.buf = buf.split(b"\r\n\r\n", 1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise RuntimeError(f"websocket upgrade refused: {head[:200]!r}")
        self._id = 0

    def _read(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(1 << 20)
            if not chunk:
                raise EOFError("devtools connection closed")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def send(self, text: str) -> None:
        data = text.encode()
        n = len(data)
        head = bytes([0x81])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 1 << 16:
            head += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def recv(self) -> str:
        msg = b""
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._read(8))[0]
            msg += self._read(n)
            if b0 & 0x80:
                return msg.decode()

    def call(self, method: str, **params) -> dict:
        self._id += 1
        me = self._id
        self.send(json.dumps({"id": me, "method": method, "params": params}))
        while True:
            m = json.loads(self.recv())
            if m.get("id") == me:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})


def start_sim(args: argparse.Namespace) -> tuple[subprocess.Popen, str]:
    """`dsa sim --viewer web` in the background; returns it and the web viewer URL."""
    cmd = [sys.executable, "-m", "dsa.cli", "sim", "--viewer", "web", "--no-progress",
           "--duration", str(args.duration), "--seed", str(args.seed), "--robots", str(args.robots),
           "--scenario", args.scenario, "--linger", str(args.wait + 120)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    url = None
    deadline = time.monotonic() + 300
    assert proc.stderr is not None
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        sys.stderr.write("  sim: " + line)
        if "web viewer:" in line:
            url = line.split("web viewer:", 1)[1].strip()
        if "run finished" in line:  # everything is logged and still served
            break
    if url is None:
        proc.kill()
        raise SystemExit("dsa sim did not print a web viewer URL")
    return proc, url


def capture(url: str, out: Path, width: int, height: int, wait: float) -> None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if chromium is None:
        raise SystemExit("chromium not found: apt-get update && apt-get install -y chromium")
    profile = tempfile.mkdtemp(prefix="dsa-chromium-")
    proc = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                             f"--window-size={width},{height}", "--remote-debugging-address=127.0.0.1",
                             "--remote-debugging-port=0", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port_file = Path(profile) / "DevToolsActivePort"
        for _ in range(300):
            if port_file.exists() and port_file.read_text().strip():
                break
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30))
        page = next(p for p in pages if p["type"] == "page")
        ws = _WebSocket(page["webSocketDebuggerUrl"], timeout=wait + 60)
        ws.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        ws.call("Page.navigate", url=url)
        time.sleep(wait)  # the wasm viewer loads, fetches the recording and lays out the blueprint
        shot = ws.call("Page.captureScreenshot", format="png")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(base64.b64decode(shot["data"]))
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(profile, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "view.png")
    ap.add_argument("--duration", type=float, default=40.02,
                    help="simulated seconds (40.02: the last frame, t = 40 s, is a timestep boundary, "
                         "so the observation factors made then are on screen)")
    ap.add_argument("--seed", type=int, default=3, help="seed 3 converges (t_conv 59 s): at 40 s, half way")
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--scenario", default="convergence")
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--height", type=int, default=900)
    ap.add_argument("--wait", type=float, default=30.0, help="seconds to let the viewer load before the shot")
    args = ap.parse_args()
    sim, url = start_sim(args)
    try:
        print(f"viewer: {url}", file=sys.stderr)
        capture(url, args.out, args.width, args.height, args.wait)
    finally:
        sim.send_signal(signal.SIGINT)  # ends the linger
        try:
            sim.wait(20)
        except subprocess.TimeoutExpired:
            sim.kill()
    print(f"saved {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
