"""``spinal view``: open a recording in the rerun web viewer served on 127.0.0.1, or in the native viewer.

The rerun command-line viewer that ships with rerun-sdk (the ``rerun_cli``
package) does the serving: ``rerun --serve-web --bind 127.0.0.1`` hosts the web
viewer over HTTP and a gRPC proxy that holds the recording; the page connects
to the proxy. Both listen on 127.0.0.1 only, so a headless server is reached
through an SSH tunnel (README).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from spinal.errors import InputError
from spinal.ports import HOST
from spinal.tables import check_path, existing_file

RRD_MAGIC = b"RRF2"
WEB_LINE = re.compile(r"Hosting a web-viewer at http://[^:\s]+:(\d+)")
GRPC_LINE = re.compile(r"Listening for gRPC connections on [^:\s]+:(\d+)")


def rerun_binary() -> list[str]:
    """The command that starts the rerun viewer installed with rerun-sdk (beside this Python)."""
    import rerun_cli

    folder = Path(rerun_cli.__file__).parent
    for candidate in (folder / "rerun", folder / "rerun.exe", folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun"):
        if candidate.is_file():
            return [str(candidate)]
    return [sys.executable, "-m", "rerun_cli"]


def check_recording(path: str | Path, whole: bool = True) -> Path:
    """``path`` when it is a rerun recording file (its first bytes and, with ``whole``, every frame:
    a truncated or damaged file is refused, not served), else InputError."""
    path = existing_file(check_path(path), "a recording written by spinal (.rrd)")
    with path.open("rb") as handle:
        head = handle.read(len(RRD_MAGIC))
    if head != RRD_MAGIC:
        raise InputError(path, "not a rerun recording", expected=f"a file starting with {RRD_MAGIC!r}", found=head)
    if whole:
        from spinal.review import read_recording

        read_recording(path)
    return path


def web_command(recording: Path, web_port: int, grpc_port: int) -> list[str]:
    """The rerun command that serves the web viewer and the recording on 127.0.0.1."""
    return [*rerun_binary(), "--serve-web", "--bind", HOST, "--port", str(grpc_port),
            "--web-viewer-port", str(web_port), "--hide-welcome-screen", str(recording)]


def viewer_url(web_port: int, grpc_port: int) -> str:
    """The page to open: the web viewer, connected to the recording's gRPC proxy (both 127.0.0.1)."""
    proxy = f"rerun+http://{HOST}:{grpc_port}/proxy"
    return f"http://{HOST}:{web_port}/?url={quote(proxy, safe='')}"


@dataclass
class WebViewer:
    """A running ``rerun --serve-web`` child and the URL of its page."""

    process: subprocess.Popen
    url: str
    web_port: int
    grpc_port: int

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=10)


def start_web_viewer(recording: Path, web_port: int = 0, grpc_port: int = 0) -> WebViewer:
    """Start the web viewer for ``recording`` and wait until both ports listen (read from rerun's log).

    InputError when rerun stops before it serves (its last line in the message).
    """
    env = dict(os.environ, RUST_LOG="info")
    process = subprocess.Popen(web_command(recording, web_port, grpc_port), stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, env=env)
    web = grpc = None
    last = ""
    for line in process.stdout:
        last = line.strip() or last
        grpc = grpc or _port(GRPC_LINE, line)
        web = web or _port(WEB_LINE, line)
        if web and grpc:
            break
    if not (web and grpc):
        process.wait(timeout=10)
        raise InputError(recording, f"the rerun viewer stopped before serving ({last})")
    _drain(process)
    return WebViewer(process, viewer_url(web, grpc), web, grpc)


def _port(pattern: re.Pattern, line: str) -> int | None:
    match = pattern.search(line)
    return int(match.group(1)) if match else None


def _drain(process: subprocess.Popen) -> None:
    """Keep reading the child's output in the background so it never blocks on a full pipe."""
    import threading

    threading.Thread(target=lambda: [None for _ in process.stdout], daemon=True).start()


def native_viewer(recording: Path) -> int:
    """Run the native viewer on ``recording`` (needs a display); its exit status."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise InputError(None, "no display (DISPLAY and WAYLAND_DISPLAY are unset); leave out --native to serve "
                               "the web viewer instead", key="--native")
    return subprocess.call([*rerun_binary(), str(recording)])
