"""The Rerun options of `dsa sim` and `dsa run`, and the Recorder set-up behind them.

    --viewer native|web|none  native spawns the Rerun viewer (needs a display); web serves the
                              web viewer on 127.0.0.1 and prints its URL on stderr; default:
                              native where there is a display, else none
    --web-host ADDR           web: the address the viewer and its data server listen on
                              (default 127.0.0.1; 0.0.0.0 opens both to the network)
    --rrd FILE                write a recording; default <--out>/recording.rrd with --out
    --no-rrd                  no recording file, even with --out
    --connect URL             log to a viewer that is already running (rerun+http://.../proxy)
    --linger S                web: keep serving S seconds after the run (default: until Ctrl-C)
    --log-rate HZ             logged frames per simulated second (default 10)
    --log-graphs              also log local factor graphs under world/robots/<id>/graph
    --web-port, --grpc-port   ports of --viewer web (busy ports are replaced by free ones)

Rules:
1. No sink asked for, no Recorder: `open_recorder` returns None and rerun is not even imported,
   so a run without a view costs nothing.
2. Messages go to stderr, one line each; stdout stays the run's result (--json stays one object).
3. The world core never sees any of this: callers pass `recorder.log_tick` to the world loop
   (deploy/runners/inprocess.py's on_tick) and call `recorder.close()` after printing their result.
4. --viewer web binds loopback unless --web-host says otherwise. Rerun 0.41's in-process
   `rr.serve_web_viewer(web_port, open_browser, connect_to)` has no bind address and listens
   on every interface, so the web viewer is the Rerun CLI (`rerun --serve-web --bind ADDR`,
   which binds its page and its gRPC data server there) as a child process that
   `recorder.close()` stops, also after an aborted run.
"""

from __future__ import annotations

import atexit
import importlib.util
import ipaddress
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dsa.protocol.errors import SettingsError

if TYPE_CHECKING:  # rerun is imported only when a recorder is opened
    from dsa.settings import RunSettings
    from dsa.shells.recorder import Recorder

VIEWERS = ("native", "web", "none")
DEFAULT_WEB_PORT = 9090
DEFAULT_GRPC_PORT = 9876
DEFAULT_WEB_HOST = "127.0.0.1"
"""--viewer web listens on this machine only unless --web-host opens it up."""
WEB_SERVER_MEMORY = "1GiB"
"""How much of the run the web viewer's data server keeps for browsers that connect late."""
WEB_START_TIMEOUT_S = 30.0
RRD_NAME = "recording.rrd"
LIVE_FLUSH_S = 0.2
"""Wall seconds between hand-overs to Rerun with a live viewer: the view lags at most this."""
FILE_FLUSH_S = 2.0
"""The same for a recording file alone: fewer, larger batches (cheaper)."""


def has_display() -> bool:
    """True where a native window can open: X11/Wayland on Linux, always on macOS/Windows."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _note(msg: str) -> None:
    print(f"dsa: {msg}", file=sys.stderr, flush=True)


def _family(host: str) -> socket.AddressFamily:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def _port(preferred: int, host: str = "127.0.0.1") -> int:
    """preferred if it is free on host, else a free one the OS picks (0 means pick)."""
    for port in ((preferred, 0) if preferred else (0,)):
        with socket.socket(_family(host), socket.SOCK_STREAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
            return int(s.getsockname()[1])
    raise SettingsError(f"no free TCP port on {host}")


def _listening(port: int, timeout: float, host: str = "127.0.0.1", alive=lambda: True) -> bool:
    """Whether something accepts TCP connections on host:port within timeout seconds (and
    while alive() holds)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection((host, port), timeout=0.5):
                return True
        except OSError:
            if time.monotonic() >= deadline or not alive():
                return False
            time.sleep(0.1)


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


def web_host(value: str) -> str:
    """--web-host checked: an IP address of this machine to bind, or a wildcard (0.0.0.0, ::)."""
    try:
        return str(ipaddress.ip_address(value))
    except ValueError:
        raise SettingsError(f"--web-host must be an IP address such as 127.0.0.1 or 0.0.0.0, not {value!r}") from None


def rerun_binary() -> str:
    """The Rerun CLI that rerun-sdk ships (rerun_cli/), not the `rerun` wrapper script on PATH:
    the wrapper runs the binary as its own child, and stopping the wrapper leaves it running."""
    if os.environ.get("RERUN_CLI_PATH"):  # rerun_cli's own override
        return os.environ["RERUN_CLI_PATH"]
    spec = importlib.util.find_spec("rerun_cli")
    if spec is None or spec.origin is None:
        raise SettingsError("--viewer web needs the Rerun CLI that rerun-sdk ships (rerun_cli): "
                            "reinstall rerun-sdk, or use --rrd FILE")
    here = Path(spec.origin).parent
    for cand in (here / "Rerun.app" / "Contents" / "MacOS" / "Rerun", here / "rerun", here / "rerun.exe"):
        if cand.is_file():
            return str(cand)
    raise SettingsError(f"--viewer web: no Rerun CLI binary in {here}; reinstall rerun-sdk, or use --rrd FILE")


def web_viewer_command(binary: str, host: str, web_port: int, grpc_port: int) -> list[str]:
    """`rerun --serve-web` bound to host: the viewer page on web_port, the data on grpc_port.

    Off loopback, the data server must also accept the page's cross-origin requests from
    whatever name the browser used for this machine (Rerun allows only localhost origins by
    default, so a remote browser would load the page but no data)."""
    cmd = [binary, "--serve-web", "--bind", host, "--web-viewer-port", str(web_port), "--port", str(grpc_port),
           "--server-memory-limit", WEB_SERVER_MEMORY]
    if not ipaddress.ip_address(host).is_loopback:
        cmd += ["--cors-allow-origin", f"http://*:{web_port}"]
    return cmd


@dataclass
class WebViewer:
    """The web viewer as a child process: `rerun --serve-web --bind HOST` (rule 4)."""

    process: subprocess.Popen
    host: str
    web_port: int
    grpc_port: int

    @property
    def local_host(self) -> str:
        """Where this process reaches the servers: loopback when they listen on every interface."""
        if ipaddress.ip_address(self.host).is_unspecified:
            return "::1" if ":" in self.host else "127.0.0.1"
        return self.host

    @property
    def sink_url(self) -> str:
        """The data server, for this process's own GrpcSink."""
        return f"rerun+http://{_url_host(self.local_host)}:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        """The page to open in a browser, with the data server it should connect to."""
        public = self.host
        if ipaddress.ip_address(public).is_unspecified:
            public = socket.gethostname()  # any address of this machine will do
        data = f"rerun+http://{_url_host(public)}:{self.grpc_port}/proxy"
        return f"http://{_url_host(public)}:{self.web_port}/?url={urllib.parse.quote(data, safe=':/')}"

    def stop(self) -> None:
        """Stop the servers (idempotent)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=5)


def start_web_viewer(host: str, web_port: int, grpc_port: int) -> WebViewer:
    """Start the web viewer on host and wait until both its servers accept connections."""
    host = web_host(host)
    web_port, grpc_port = _port(web_port, host), _port(grpc_port, host)
    log = tempfile.TemporaryFile(mode="w+b")  # noqa: SIM115 -- the child writes to it after this returns
    env = dict(os.environ)
    env.setdefault("RUST_LOG", "warn")  # its warnings and errors only, for the message below
    proc = subprocess.Popen(web_viewer_command(rerun_binary(), host, web_port, grpc_port), stdin=subprocess.DEVNULL,
                            stdout=log, stderr=log, env=env)
    viewer = WebViewer(proc, host, web_port, grpc_port)
    atexit.register(viewer.stop)  # a net under every exit path; recorder.close() stops it first
    up = all(_listening(port, WEB_START_TIMEOUT_S, viewer.local_host, alive=lambda: proc.poll() is None)
             for port in (grpc_port, web_port))
    if not up:
        viewer.stop()
        log.seek(0)
        lines = [re.sub(r"\x1b\[[0-9;]*m", "", ln).strip() for ln in log.read().decode(errors="replace").splitlines()]
        last = next((ln for ln in reversed(lines) if ln), "no output")
        log.close()
        raise SettingsError(f"the Rerun web viewer did not start on {host} (ports {web_port}, {grpc_port}): {last}")
    log.close()  # the child keeps writing to its own descriptor; nobody reads it
    return viewer


def viewer_mode(args: Any) -> str:
    """The effective --viewer: the default and a missing display resolved, with a note."""
    mode = getattr(args, "viewer", None)
    if mode is None:
        return "native" if has_display() else "none"
    if mode == "native" and not has_display():
        _note("--viewer native needs a display (DISPLAY/WAYLAND_DISPLAY unset): no viewer; "
              "try --viewer web or --rrd FILE")
        return "none"
    return mode


def rrd_path(args: Any) -> Path | None:
    if getattr(args, "no_rrd", False):
        return None
    if getattr(args, "rrd", None):
        return Path(args.rrd)
    if getattr(args, "out", None):
        return Path(args.out) / RRD_NAME
    return None


def open_recorder(args: Any, settings: RunSettings, *,
                  recording_id: str | None = None) -> Recorder | None:
    """A Recorder logging to the sinks the options ask for, or None when they ask for none.

    Processes that pass the same recording_id (and this project's application id) write one
    recording: `recorder.recording_id` is the id to hand to them.
    """
    mode = viewer_mode(args)
    rrd = rrd_path(args)
    connect = getattr(args, "connect", None)
    if mode == "none" and rrd is None and not connect:
        return None
    rate = float(getattr(args, "log_rate", 10.0))
    if not rate > 0:
        raise SettingsError(f"--log-rate must be positive, not {rate:g}")

    import rerun as rr

    from dsa.shells.recorder import Recorder, default_blueprint, new_recording

    rec = new_recording(recording_id)
    sinks: list[Any] = []
    if rrd is not None:
        rrd.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(rrd)))
    if connect:
        sinks.append(rr.GrpcSink(connect))
    url = None
    if mode == "native":
        port = DEFAULT_GRPC_PORT
        try:
            rr.spawn(port=port, connect=False, recording=rec)
            up = _listening(port, 1.0)  # spawn itself already waited for it
        except Exception as e:  # noqa: BLE001 -- no viewer binary, no display, ...: run on without a view
            _note(f"could not spawn the Rerun viewer ({e}): no live view")
        else:
            if up:
                sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
            else:  # e.g. DISPLAY set but no X server: the viewer exits at once
                _note(f"the Rerun viewer did not start listening on 127.0.0.1:{port}: no live view")
    web = None
    if mode == "web":
        web = start_web_viewer(getattr(args, "web_host", DEFAULT_WEB_HOST), getattr(args, "web_port", DEFAULT_WEB_PORT),
                               getattr(args, "grpc_port", DEFAULT_GRPC_PORT))
        sinks.append(rr.GrpcSink(web.sink_url))
        url = web.url
    if not sinks:
        return None
    try:
        graphs = bool(getattr(args, "log_graphs", False))
        rec.set_sinks(*sinks, default_blueprint=default_blueprint(settings.world, graphs=graphs))
        if url is not None:
            _note(f"web viewer: {url}")
        if rrd is not None:
            _note(f"recording: {rrd}")
        live = len(sinks) > (rrd is not None)  # a viewer or server is listening, not just the file
        recorder = Recorder(rec, settings.world, t_node=settings.firmware.t_node, rate_hz=rate,
                            flush_s=LIVE_FLUSH_S if live else FILE_FLUSH_S)
    except BaseException:
        if web is not None:
            web.stop()
        raise
    if web is not None:
        recorder.on_close.append(lambda: _linger(url, getattr(args, "linger", None)))
        recorder.after_close.append(web.stop)
    return recorder


def _linger(url: str | None, seconds: float | None) -> None:
    """Keep the process (and so the web viewer's servers) alive after the run."""
    try:
        if seconds is None:
            _note(f"run finished; still serving {url} - Ctrl-C to exit")
            while True:
                time.sleep(3600)
        elif seconds > 0:
            _note(f"run finished; serving {url} for {seconds:g} s more (Ctrl-C to exit)")
            time.sleep(seconds)
    except KeyboardInterrupt:
        pass


def log_final_graphs(recorder: Recorder, tick: int, graphs: list[dict]) -> None:
    """--log-graphs of `dsa sim`: every robot's final local factor graph, at the last tick."""
    recorder.log_graphs(tick, graphs)
