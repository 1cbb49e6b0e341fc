"""The run browser: a small HTTP server over a directory of runs (`adaptive-tracking serve`).

A *run* is any folder under the served directory that holds a `metrics.json` (found
recursively: `DIR/case1`, `DIR/bench/panda-abttc`, ...). `/` lists the runs with their key
metrics per controller and links to each replay, figure, log and metrics file; `/<run>/` shows
one run with its figures inline; any other path serves a file under the directory.

Safety: only regular files under the served directory are served. The URL path is decoded
once and must be relative, without `.`/`..` or hidden segments, backslashes or NUL; the file
must resolve (symlinks followed) inside the directory. Anything else is 403 or 404. The
server binds 127.0.0.1 by default, serves requests in threads (stdlib
`ThreadingHTTPServer`), and `serve_forever` stops cleanly on Ctrl-C.
"""

from __future__ import annotations

import html
import json
import math
import mimetypes
import os
import shutil
import sys
import threading
import urllib.parse
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from adaptive_tracking.exceptions import ServeError

METRIC_COLUMNS = (
    ("rms_error_tail", "RMS error tail", "m"),
    ("max_error_tail", "max error tail", "m"),
    ("settle_time_1cm", "settle 1 cm", "s"),
    ("settle_time_1mm", "settle 1 mm", "s"),
    ("max_torque", "max torque", "N m"),
    ("diverged", "diverged", ""),
    ("wall_time_s", "wall time", "s"),
)
CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".htm": "text/html; charset=utf-8",
    ".json": "application/json",
    ".png": "image/png",
    ".svg": "image/svg+xml",
    ".pdf": "application/pdf",
    ".csv": "text/csv; charset=utf-8",
    ".md": "text/markdown; charset=utf-8",
    ".txt": "text/plain; charset=utf-8",
    ".log": "text/plain; charset=utf-8",
    ".npz": "application/octet-stream",
}
FIGURE_SUFFIXES = (".png", ".svg")


# --------------------------------------------------------------------------- runs


@dataclass
class RunInfo:
    """A run folder: its path relative to the served root (POSIX), metrics per controller
    (or an error text when metrics.json is unreadable) and the files it offers."""

    path: str
    controllers: dict[str, dict] = field(default_factory=dict)
    error: str | None = None
    replays: list[str] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    others: list[str] = field(default_factory=list)


def _looks_like_metrics(value) -> bool:
    return isinstance(value, dict) and any(key for key, _, _ in METRIC_COLUMNS if key in value)


def _controllers(metrics) -> dict[str, dict]:
    """metrics.json is {"abttc": {...}, "ajac": {...}} (paper, run) or one flat dict."""
    if _looks_like_metrics(metrics):
        name = str(metrics.get("controller", "run"))
        return {name: metrics}
    if isinstance(metrics, dict):
        return {str(k): v for k, v in metrics.items() if _looks_like_metrics(v)}
    return {}


def find_runs(root: Path) -> list[RunInfo]:
    """Runs under `root`, sorted by path. Symlinked folders are not followed (they could lead
    out of the served directory); hidden folders are skipped."""
    root = Path(root).resolve()
    runs = []
    for folder, dirs, files in os.walk(root, followlinks=False):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        if "metrics.json" not in files:
            continue
        here = Path(folder)
        relative = here.relative_to(root).as_posix()
        info = RunInfo(path="" if relative == "." else relative)
        try:
            info.controllers = _controllers(json.loads((here / "metrics.json").read_text()))
            if not info.controllers:
                info.error = "metrics.json has no controller metrics"
        except (OSError, ValueError) as error:
            info.error = f"unreadable metrics.json ({type(error).__name__})"
        for name in sorted(files):
            if name.startswith(".") or not _inside(root, here / name):
                continue
            if name.endswith(".html"):
                info.replays.append(name)
            elif name.endswith(FIGURE_SUFFIXES):
                info.figures.append(name)
            else:
                info.others.append(name)
        runs.append(info)
    return sorted(runs, key=lambda r: r.path)


def _inside(root: Path, candidate: Path) -> bool:
    try:
        candidate.resolve().relative_to(root)
        return True
    except (ValueError, OSError, RuntimeError):
        return False


# --------------------------------------------------------------------------- pages


def _format(value, unit: str) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if value is None:
        return "&ndash;"
    if isinstance(value, (int, float)):
        if not math.isfinite(value):
            return html.escape(str(value))
        if unit == "m":
            return f"{value * 1000:.3g} mm"
        return f"{value:.4g} {unit}".strip()
    return html.escape(str(value))


def _link(run: RunInfo, name: str) -> str:
    prefix = f"/{run.path}/" if run.path else "/"
    return urllib.parse.quote(prefix + name)


_STYLE = """
body { font: 14px sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin-top: 1em; }
th, td { border-bottom: 1px solid #ddd; padding: 4px 10px; text-align: left; vertical-align: top; }
th { background: #f3f4f7; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
.bad { color: #b00; font-weight: bold; }
.dim { color: #666; }
img { max-width: 48%; margin: 4px; border: 1px solid #ddd; }
"""


def index_page(root: Path, runs: list[RunInfo]) -> str:
    header = "".join(f"<th>{html.escape(label)}</th>" for _, label, _ in METRIC_COLUMNS)
    rows = []
    for run in runs:
        name = html.escape(run.path or ".")
        links = " ".join(f'<a href="{_link(run, f)}">{html.escape(f)}</a>'
                         for f in run.replays + run.figures + run.others)
        entries = list(run.controllers.items()) or [("", {})]
        for k, (controller, metrics) in enumerate(entries):
            cells = []
            for key, _, unit in METRIC_COLUMNS:
                value = metrics.get(key)
                klass = "num bad" if key == "diverged" and value else "num"
                cells.append(f'<td class="{klass}">{_format(value, unit) if metrics else ""}</td>')
            first = (f'<td rowspan="{len(entries)}"><a href="{urllib.parse.quote("/" + run.path + "/" if run.path else "/")}">{name}</a>'
                     + (f'<br><span class="bad">{html.escape(run.error)}</span>' if run.error else "")
                     + "</td>") if k == 0 else ""
            last = f'<td rowspan="{len(entries)}">{links}</td>' if k == 0 else ""
            rows.append(f"<tr>{first}<td>{html.escape(controller)}</td>{''.join(cells)}{last}</tr>")
    body = ("<table><tr><th>run</th><th>controller</th>" + header + "<th>files</th></tr>"
            + "".join(rows) + "</table>") if runs else "<p>No runs yet (a run is a folder with a metrics.json).</p>"
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>runs in {html.escape(root.name)}"
            f"</title><style>{_STYLE}</style></head><body><h1>Runs in {html.escape(str(root))}</h1>"
            f"<p class='dim'>{len(runs)} run(s); errors in mm over the second half of each run.</p>"
            f"{body}</body></html>")


def run_page(run: RunInfo) -> str:
    title = html.escape(run.path or ".")
    metrics = "".join(
        f"<tr><td>{html.escape(c)}</td>"
        + "".join(f"<td class='num'>{_format(m.get(k), u)}</td>" for k, _, u in METRIC_COLUMNS)
        + "</tr>" for c, m in run.controllers.items())
    header = "".join(f"<th>{html.escape(label)}</th>" for _, label, _ in METRIC_COLUMNS)
    replays = "".join(f'<li><a href="{_link(run, f)}">{html.escape(f)}</a></li>' for f in run.replays)
    files = "".join(f'<li><a href="{_link(run, f)}">{html.escape(f)}</a></li>' for f in run.others)
    figures = "".join(f'<a href="{_link(run, f)}"><img src="{_link(run, f)}" alt="{html.escape(f)}"></a>'
                      for f in run.figures)
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{title}</title>"
            f"<style>{_STYLE}</style></head><body><p><a href='/'>&larr; all runs</a></p>"
            f"<h1>{title}</h1><table><tr><th>controller</th>{header}</tr>{metrics}</table>"
            f"<h2>Replays</h2><ul>{replays or '<li>none</li>'}</ul>"
            f"<h2>Files</h2><ul>{files or '<li>none</li>'}</ul><h2>Figures</h2>{figures or 'none'}"
            "</body></html>")


# --------------------------------------------------------------------------- HTTP


class RunRequestHandler(BaseHTTPRequestHandler):
    """GET/HEAD only; see the module docstring for what is served."""

    server_version = "adaptive-tracking-serve"
    protocol_version = "HTTP/1.1"

    @property
    def root(self) -> Path:
        return self.server.root  # type: ignore[attr-defined]

    def log_message(self, format: str, *args) -> None:
        if not getattr(self.server, "quiet", False):
            sys.stderr.write(f"{self.address_string()} - {format % args}\n")

    def do_HEAD(self) -> None:
        self._respond(head=True)

    def do_GET(self) -> None:
        self._respond(head=False)

    def _send(self, status: int, body: bytes, content_type: str, head: bool) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def _error(self, status: int, reason: str, head: bool) -> None:
        body = f"{status} {HTTPStatus(status).phrase}: {reason}\n".encode()
        self._send(status, body, "text/plain; charset=utf-8", head)

    def _respond(self, head: bool) -> None:
        # Not urlsplit: it would read "//etc/passwd" as a host name plus "/passwd".
        raw = self.path.split("?", 1)[0].split("#", 1)[0]
        try:
            decoded = urllib.parse.unquote(raw, errors="strict")
        except UnicodeDecodeError:
            return self._error(400, "the path is not valid UTF-8", head)
        relative = decoded[1:] if decoded.startswith("/") else decoded
        segments = [s for s in relative.split("/") if s != ""]
        if (not decoded.startswith("/") or decoded.startswith("//") or "\\" in decoded
                or "\x00" in decoded or any(s in (".", "..") for s in segments)):
            return self._error(403, "path outside the served directory", head)
        if any(s.startswith(".") for s in segments):
            return self._error(404, "not found", head)
        root = self.root
        target = root.joinpath(*segments)
        if not _inside(root, target):
            return self._error(403, "path outside the served directory", head)
        if not segments:
            page = index_page(root, find_runs(root))
            return self._send(200, page.encode(), "text/html; charset=utf-8", head)
        if target.is_dir():
            if not (target / "metrics.json").is_file():
                return self._error(404, "no run here", head)
            if not raw.endswith("/"):
                self.send_response(301)
                self.send_header("Location", urllib.parse.quote(decoded + "/"))
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            run = next((r for r in find_runs(target) if r.path == ""), None)
            if run is None:
                return self._error(404, "no run here", head)
            run.path = target.resolve().relative_to(root).as_posix()
            return self._send(200, run_page(run).encode(), "text/html; charset=utf-8", head)
        if not target.is_file():
            return self._error(404, "not found", head)
        self._send_file(target, head)

    def _send_file(self, target: Path, head: bool) -> None:
        content_type = CONTENT_TYPES.get(target.suffix.lower())
        if content_type is None:
            content_type = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
        try:
            handle = target.open("rb")
        except OSError:
            return self._error(404, "not found", head)
        with handle:
            size = os.fstat(handle.fileno()).st_size
            self.send_response(200)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(size))
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            if not head:
                shutil.copyfileobj(handle, self.wfile, 1 << 16)


class RunServer(ThreadingHTTPServer):
    """ThreadingHTTPServer serving `root`; `url` is where it listens."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, root: Path, host: str, port: int, quiet: bool = False) -> None:
        self.root = root
        self.quiet = quiet
        super().__init__((host, port), RunRequestHandler)

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        shown = f"[{host}]" if ":" in str(host) else host
        return f"http://{shown}:{port}/"


def make_server(directory, host: str = "127.0.0.1", port: int = 8000,
                quiet: bool = False) -> RunServer:
    """Bind the server (not yet serving). Raises ServeError with a one-line reason."""
    root = Path(directory).expanduser()
    if not root.is_dir():
        raise ServeError(f"not a directory: {root}")
    if not (0 <= int(port) <= 65535):
        raise ServeError(f"bad --port {port}: use 0..65535")
    try:
        return RunServer(root.resolve(), host, int(port), quiet=quiet)
    except PermissionError as error:
        raise ServeError(f"cannot listen on {host}:{port}: permission denied "
                         "(ports below 1024 need privileges; try --port 8000)") from error
    except OSError as error:
        if error.errno in (98, 48, 10048):  # EADDRINUSE on Linux, macOS, Windows
            raise ServeError(f"port {port} on {host} is already in use; choose another with "
                             "--port (or --port 0 for any free port)") from error
        raise ServeError(f"cannot listen on {host}:{port}: {error.strerror or error}") from error


def start_server(directory, host: str = "127.0.0.1", port: int = 0,
                 quiet: bool = True) -> tuple[RunServer, threading.Thread]:
    """Serve in a background thread (for tests and tools). Stop it with
    `server.shutdown(); server.server_close()`; port 0 picks a free port (`server.url`)."""
    server = make_server(directory, host, port, quiet=quiet)
    thread = threading.Thread(target=server.serve_forever, name="run-server", daemon=True)
    thread.start()
    return server, thread
