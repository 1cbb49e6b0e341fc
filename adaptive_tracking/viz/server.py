"""The run browser: a small HTTP server over a directory of runs (`adaptive-tracking serve`).

A *run* is any folder under the served directory that holds a `metrics.json` (found
recursively: `DIR/case1`, `DIR/bench/panda-abttc`, ...). A *study* is a folder holding a
`results.parquet` or `study.json` (`adaptive-tracking study`; see `viz.study_page`). `/` lists
the studies (name, case counts, files) and the runs with their key metrics per controller and
links to each replay, figure, log and metrics file; `/<run>/` shows one run with its figures
inline; `/<study>/` shows the study's report (study.md as HTML) with its plots; any other path
serves a file under the directory.

Safety: only regular files under the served directory are served. The URL path is decoded
once and must be relative, without `.`/`..` or hidden segments, backslashes or NUL; the file
must resolve (symlinks followed) inside the directory. Anything else is 403 or 404. A Host
header that does not name this server is refused (403), against DNS rebinding (`HostPolicy`).

Serving: the server binds 127.0.0.1 by default. One loop thread accepts connections and
watches idle ones; a bounded pool of worker threads serves requests; idle keep-alive
connections are closed after a timeout; the listen backlog is 512 (see `RunServer` for why
the stdlib's ThreadingHTTPServer was not enough). A client that hangs up is logged as one line.
`request_stop()` (signal-safe) ends `serve_forever`; `server_close()` then stops every worker at
once, by shutting down their sockets.

This module is long because a server that holds a crowd on the standard library alone
needs its own connection loop (bounded worker pool, idle timeouts, keep-alive, Host checks)
beside the pages it serves; both halves change together when a page needs a new header.
"""

from __future__ import annotations

import collections
import html
import ipaddress
import json
import mimetypes
import os
import selectors
import socket
import socketserver
import sys
import threading
import time
import urllib.parse
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler
from pathlib import Path

from adaptive_tracking.io import formatting
from adaptive_tracking.exceptions import ServeError
from adaptive_tracking.viz import study_page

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
SMALL_FILE = 256 * 1024  # files up to this size go out with their headers in one write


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
        # os.walk does not enter symlinked folders, so a regular file here is inside root:
        # only symlinks need resolving (resolving every file was most of the index's cost).
        try:
            with os.scandir(here) as entries:
                links = {entry.name for entry in entries if entry.is_symlink()}
        except OSError:
            links = set(files)
        outside = {name for name in links if not study_page.inside(root, here / name)}
        if "metrics.json" in outside:
            info.error = "metrics.json points outside the served directory"
        else:
            try:
                info.controllers = _controllers(json.loads((here / "metrics.json").read_text()))
                if not info.controllers:
                    info.error = "metrics.json has no controller metrics"
            except (OSError, ValueError) as error:
                info.error = f"unreadable metrics.json ({type(error).__name__})"
        for name in sorted(files):
            if name.startswith(".") or name in outside:
                continue
            if name.endswith(".html"):
                info.replays.append(name)
            elif name.endswith(FIGURE_SUFFIXES):
                info.figures.append(name)
            else:
                info.others.append(name)
        runs.append(info)
    return sorted(runs, key=lambda r: r.path)


_WATCHED_FILES = frozenset({"metrics.json", study_page.REPORT, study_page.ANALYSIS})


def tree_signature(folder: Path) -> tuple:
    """What `find_runs(folder)` depends on, cheaply: the modification time of every folder it
    walks (adding, removing, renaming or re-linking an entry changes its folder's) and the
    stat of every metrics.json and study report file (rewritten in place). Equal signatures,
    equal runs and studies."""
    parts = []
    for here, dirs, files in os.walk(folder, followlinks=False):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        try:
            parts.append((here, os.stat(here).st_mtime_ns))
            for name in _WATCHED_FILES.intersection(files):
                stat = os.stat(os.path.join(here, name))
                parts.append((name, stat.st_mtime_ns, stat.st_size, stat.st_ino))
        except OSError:
            parts.append((here, None))
    return tuple(parts)


class PageCache:
    """Rendered index and run pages, reused while `tree_signature` of what they show is
    unchanged: a crowd asking for `/` costs one rendering, not one each. Bounded (LRU)."""

    def __init__(self, size: int = 128) -> None:
        self.size = size
        self._pages: collections.OrderedDict = collections.OrderedDict()
        self._lock = threading.Lock()
        self._render_lock = threading.Lock()  # one rendering at a time: no thundering herd

    def get(self, key, folder: Path, render):
        signature = tree_signature(folder)
        with self._lock:
            hit = self._pages.get(key)
            if hit is not None and hit[0] == signature:
                self._pages.move_to_end(key)
                return hit[1]
        with self._render_lock:
            with self._lock:
                hit = self._pages.get(key)
                if hit is not None and hit[0] == signature:
                    return hit[1]
            page = render()
            with self._lock:
                self._pages[key] = (signature, page)
                self._pages.move_to_end(key)
                while len(self._pages) > self.size:
                    self._pages.popitem(last=False)
            return page


# --------------------------------------------------------------------------- pages


def _format(key: str, value) -> str:
    """A metric cell, rounded for people by `formatting` (settle times say 'not reached' or
    'from the start'); a missing value is a dash; anything odd in metrics.json is shown as text."""
    if value is None and key not in ("settle_time_1cm", "settle_time_1mm"):
        return "&ndash;"
    try:
        text = formatting.format_metric(key, value)
    except (TypeError, ValueError, OverflowError):
        text = str(value)
    return html.escape(text)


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


def index_page(root: Path, runs: list[RunInfo], studies=()) -> str:
    header = "".join(f"<th>{html.escape(label)}</th>" for _, label, _ in METRIC_COLUMNS)
    rows = []
    for run in runs:
        name = html.escape(run.path or ".")
        links = " ".join(f'<a href="{_link(run, f)}">{html.escape(f)}</a>'
                         for f in run.replays + run.figures + run.others)
        entries = list(run.controllers.items()) or [("", {})]
        for k, (controller, metrics) in enumerate(entries):
            cells = []
            for key, _, _ in METRIC_COLUMNS:
                value = metrics.get(key)
                klass = "num bad" if key == "diverged" and value else "num"
                cells.append(f'<td class="{klass}">{_format(key, value) if metrics else ""}</td>')
            first = (f'<td rowspan="{len(entries)}"><a href="{urllib.parse.quote("/" + run.path + "/" if run.path else "/")}">{name}</a>'
                     + (f'<br><span class="bad">{html.escape(run.error)}</span>' if run.error else "")
                     + "</td>") if k == 0 else ""
            last = f'<td rowspan="{len(entries)}">{links}</td>' if k == 0 else ""
            rows.append(f"<tr>{first}<td>{html.escape(controller)}</td>{''.join(cells)}{last}</tr>")
    body = ("<table><tr><th>run</th><th>controller</th>" + header + "<th>files</th></tr>"
            + "".join(rows) + "</table>") if runs else "<p>No runs yet (a run is a folder with a metrics.json).</p>"
    studies_html = study_page.studies_section(list(studies))
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>runs in {html.escape(root.name)}"
            f"</title><style>{_STYLE}</style></head><body><h1>Runs in {html.escape(str(root))}</h1>"
            f"{studies_html}"
            + ("<h2>Runs</h2>" if studies_html else "")
            + f"<p class='dim'>{len(runs)} run(s); errors in mm over the second half of each run.</p>"
            f"{body}</body></html>")


def run_page(run: RunInfo) -> str:
    title = html.escape(run.path or ".")
    metrics = "".join(
        f"<tr><td>{html.escape(c)}</td>"
        + "".join(f"<td class='num'>{_format(k, m.get(k))}</td>" for k, _, _ in METRIC_COLUMNS)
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


# --------------------------------------------------------------------------- Host check


LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})
WILDCARD_HOSTS = frozenset({"", "0.0.0.0", "::"})


def host_name(header: str | None) -> str | None:
    """The name in a Host header, lower case, without port, brackets or one trailing dot
    ('LocalHost:8000' -> 'localhost', '[::1]:80' -> '::1'); None when it is malformed."""
    if header is None:
        return None
    value = header.strip().lower()
    if value.startswith("["):
        end = value.find("]")
        if end < 0:
            return None
        name, rest = value[1:end], value[end + 1:]
        try:
            ipaddress.IPv6Address(name)
        except ValueError:
            return None
    else:
        name, colon, port = value.partition(":")
        rest = colon + port
        if ":" in port:  # a bare IPv6 address must be bracketed in a Host header
            return None
        name = name.removesuffix(".")
    if rest and not (rest[0] == ":" and rest[1:].isdigit() or rest == ":"):
        return None
    return name or None


def _is_ip_literal(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        return False


@dataclass(frozen=True)
class HostPolicy:
    """Which Host headers the server answers, against DNS rebinding: a page on evil.example
    whose name the attacker re-points at 127.0.0.1 reaches the server with `Host: evil.example`,
    so only names that mean this server are answered.

    Always: localhost, 127.0.0.1 and [::1] (any port). `--host NAME` adds NAME. A wildcard bind
    (0.0.0.0, ::) adds this machine's host name and any IP address literal: rebinding needs a
    DNS name the attacker controls, so a Host that is an address is never a rebinding attack.
    `extra` (`--allow-host`) adds names (e.g. a DNS name of this machine)."""

    names: frozenset[str]
    any_address: bool = False

    @classmethod
    def for_bind(cls, host: str, extra=()) -> HostPolicy:
        names = set(LOOPBACK_NAMES)
        bound = (host or "").strip().lower().strip("[]")
        any_address = bound in WILDCARD_HOSTS
        if any_address:
            names.add(socket.gethostname().lower())
        elif bound:
            names.add(bound)
        for name in extra:
            parsed = host_name(str(name))
            if parsed is None:
                raise ServeError(f"bad --allow-host {name!r}: give a host name or address")
            names.add(parsed)
        return cls(frozenset(names), any_address)

    def allows(self, header: str | None) -> bool:
        name = host_name(header)
        if name is None:
            return False
        return name in self.names or (self.any_address and _is_ip_literal(name))


# --------------------------------------------------------------------------- HTTP


HANGUP_ERRORS = (ConnectionError, TimeoutError)  # BrokenPipe, ConnectionReset/Aborted, timeouts


class RunRequestHandler(BaseHTTPRequestHandler):
    """GET/HEAD only; see the module docstring for what is served. One handler object lives as
    long as its connection: `RunServer` calls `handle_one_request` once per request."""

    server_version = "adaptive-tracking-serve"
    protocol_version = "HTTP/1.1"
    # Headers and body go out in separate writes; with Nagle's algorithm the body would wait
    # for the client's delayed ACK of the headers (~40 ms on Linux) on every keep-alive request.
    disable_nagle_algorithm = True
    timeout = None  # RunServer sets the socket timeouts itself

    @property
    def root(self) -> Path:
        return self.server.root  # type: ignore[attr-defined]

    def log_message(self, format: str, *args) -> None:
        if not getattr(self.server, "quiet", False):
            sys.stderr.write(f"{self.address_string()} - {format % args}\n")

    def parse_request(self) -> bool:
        # A request completed by the shutdown itself (our SHUT_RDWR ends a stalled read, and
        # the stdlib takes EOF as the end of the headers) is not served: nobody would read it.
        parsed = super().parse_request()  # reads the headers: a stalled client waits here
        if self.server.stopping:  # type: ignore[attr-defined]
            self.close_connection = True
            return False
        return parsed

    def log_request(self, code="-", size="-") -> None:
        self.server.count_request()  # type: ignore[attr-defined]
        super().log_request(code, size)

    def do_HEAD(self) -> None:
        self._respond(head=True)

    def do_GET(self) -> None:
        self._respond(head=False)

    def _connection_headers(self) -> None:
        """HTTP/1.1 keeps the connection unless the client said `Connection: close`; HTTP/1.0
        closes it unless the client asked `Connection: keep-alive` (both decided by
        parse_request). Say which, and how long an idle connection is kept."""
        if self.close_connection or self.server.stopping:  # type: ignore[attr-defined]
            self.send_header("Connection", "close")
        else:
            self.send_header("Connection", "keep-alive")
            idle = int(self.server.idle_timeout)  # type: ignore[attr-defined]
            self.send_header("Keep-Alive", f"timeout={idle}")

    def _send(self, status: int, body: bytes, content_type: str, head: bool) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        self._connection_headers()
        self._end_headers_with(b"" if head else body)

    def _end_headers_with(self, body: bytes) -> None:
        """end_headers, with `body` in the same write: one send per small response instead of
        two (the stdlib buffers headers in `_headers_buffer` until `flush_headers`)."""
        if body and isinstance(getattr(self, "_headers_buffer", None), list):
            self._headers_buffer.append(b"\r\n")
            self._headers_buffer.append(body)
            self.flush_headers()
        else:
            self.end_headers()
            if body:
                self.wfile.write(body)

    def _error(self, status: int, reason: str, head: bool) -> None:
        body = f"{status} {HTTPStatus(status).phrase}: {reason}\n".encode()
        self._send(status, body, "text/plain; charset=utf-8", head)

    def _check_host(self) -> tuple[int, str] | None:
        """None if the Host header names this server, else (status, reason) to refuse with."""
        hosts = self.headers.get_all("Host") or []
        if len(hosts) > 1:
            return 400, "more than one Host header"
        if not hosts:
            # HTTP/1.1 requires Host (RFC 9112 3.2); an HTTP/1.0 client may omit it, and a
            # browser (the only rebinding vector) always sends it.
            return None if self.request_version == "HTTP/1.0" else (400, "missing Host header")
        if self.server.host_policy.allows(hosts[0]):  # type: ignore[attr-defined]
            return None
        shown = hosts[0][:80].encode("ascii", "backslashreplace").decode()
        return 403, (f"Host {shown!r} is not a name of this server (DNS rebinding guard); "
                     "use the URL serve printed, or start serve with --allow-host")

    def _respond(self, head: bool) -> None:
        refused = self._check_host()
        if refused:
            return self._error(*refused, head)
        # Not urlsplit: it would read "//etc/passwd" as a host name plus "/passwd".
        raw = self.path.split("?", 1)[0].split("#", 1)[0]
        try:
            decoded = urllib.parse.unquote(raw, errors="strict")
        except UnicodeDecodeError:
            return self._error(400, "the path is not valid UTF-8", head)
        relative = decoded.removeprefix("/")
        segments = [s for s in relative.split("/") if s != ""]
        if (not decoded.startswith("/") or decoded.startswith("//") or "\\" in decoded
                or "\x00" in decoded or any(s in (".", "..") for s in segments)):
            return self._error(403, "path outside the served directory", head)
        if any(s.startswith(".") for s in segments):
            return self._error(404, "not found", head)
        root = self.root
        target = root.joinpath(*segments)
        if not study_page.inside(root, target):
            return self._error(403, "path outside the served directory", head)
        pages = self.server.pages  # type: ignore[attr-defined]
        if not segments:
            page = pages.get(("index",), root, lambda: index_page(
                root, find_runs(root), study_page.find_studies(root)).encode())
            return self._send(200, page, "text/html; charset=utf-8", head)
        if target.is_dir():
            study = study_page.is_study(target)
            if not study and not (target / "metrics.json").is_file():
                return self._error(404, "no run or study here", head)
            if not raw.endswith("/"):
                self.send_response(301)
                self.send_header("Location", urllib.parse.quote(decoded + "/"))
                self.send_header("Content-Length", "0")
                self._connection_headers()
                self.end_headers()
                return
            folder = target.resolve()
            if study:
                page = pages.get(("study", folder), folder, lambda: study_page.study_page(
                    study_page.read_study(root, folder), _STYLE).encode())
                return self._send(200, page, "text/html; charset=utf-8", head)
            page = pages.get(("run", folder), folder, lambda: _run_page_bytes(root, folder))
            if page is None:
                return self._error(404, "no run here", head)
            return self._send(200, page, "text/html; charset=utf-8", head)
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
            small = size <= SMALL_FILE
            body = handle.read(size) if small and not head else b""
            if small and len(body) < size and not head:
                size = len(body)  # it shrank between fstat and read: announce what we have
            self.send_response(200)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(size))
            self.send_header("X-Content-Type-Options", "nosniff")
            self._connection_headers()
            if small:
                return self._end_headers_with(body)
            self.end_headers()
            # sendfile: the kernel copies the file, without the GIL or Python chunks. At most
            # `size` bytes, as announced; if the file shrank meanwhile, the stream is out of
            # step, so the connection is not reused.
            if not head and self.connection.sendfile(handle, 0, size) < size:
                self.close_connection = True


def _run_page_bytes(root: Path, folder: Path) -> bytes | None:
    run = next((r for r in find_runs(folder) if r.path == ""), None)
    if run is None:
        return None
    run.path = folder.relative_to(root).as_posix()
    return run_page(run).encode()


class _Connection:
    """One accepted socket and the handler that reads requests from it (its buffered rfile
    may already hold the next, pipelined request)."""

    __slots__ = ("address", "deadline", "handler", "sock")

    def __init__(self, server: RunServer, sock: socket.socket, address) -> None:
        self.sock = sock
        self.address = address
        self.deadline = 0.0
        # Built without __init__, which would serve the connection to its end in one go.
        handler = RunRequestHandler.__new__(RunRequestHandler)
        handler.request, handler.client_address, handler.server = sock, address, server
        handler.setup()
        self.handler = handler

    def close(self) -> None:
        try:
            self.handler.finish()
        except OSError:
            pass
        try:
            self.sock.close()
        except OSError:
            pass


_LISTEN, _WAKE = object(), object()


class RunServer(socketserver.TCPServer):
    """The run browser's HTTP server over `root`; `url` is where it listens.

    Why not the stdlib's ThreadingHTTPServer: it listens with a backlog of 5 (a burst of 200
    clients overflows it and waits out SYN retransmits of 1, 3, 7... s), starts one thread per
    connection without bound, and lets an idle keep-alive connection hold its thread forever.
    Here one loop thread (the caller of `serve_forever`) accepts connections and watches idle
    ones with a selector; when one has a request, a bounded pool of `workers` threads serves it
    and hands the connection back. Idle connections cost no thread and are closed after
    `idle_timeout` s (fresh ones too, if they never send a request); a request that starts but
    stalls is dropped after `request_timeout` s per read or write. At most `max_connections`
    are open; more wait in the kernel's listen queue (`request_queue_size`, capped by
    net.core.somaxconn: see `listen_backlog`)."""

    allow_reuse_address = True
    request_queue_size = 512

    def __init__(self, root: Path, host: str, port: int, quiet: bool = False, *,
                 workers: int = 16, idle_timeout: float = 10.0, request_timeout: float = 10.0,
                 max_connections: int = 1024, allowed_hosts=()) -> None:
        if workers < 1 or idle_timeout <= 0 or request_timeout <= 0 or max_connections < 1:
            raise ServeError("workers, timeouts and max_connections must be positive")
        self.root = root
        self.quiet = quiet
        self.workers = int(workers)
        self.idle_timeout = float(idle_timeout)
        self.request_timeout = float(request_timeout)
        self.max_connections = int(max_connections)
        self.host_policy = HostPolicy.for_bind(host, allowed_hosts)
        self.pages = PageCache()
        self.thread_name_prefix = f"serve-worker-{id(self):x}"
        self.stopping = False  # a plain flag: request_stop may run in a signal handler
        self.requests_served = 0
        self._count_lock = threading.Lock()
        self._connections: set[_Connection] = set()
        self._connections_lock = threading.Lock()
        self._returned: collections.deque[_Connection] = collections.deque()
        self._loop_running = False
        self._listen_paused = False
        self._loop_done = threading.Event()
        self._loop_done.set()
        self._wake_receive, self._wake_send = socket.socketpair()
        self._wake_receive.setblocking(False)
        self._wake_send.setblocking(False)
        self._pool = ThreadPoolExecutor(max_workers=self.workers,
                                        thread_name_prefix=self.thread_name_prefix)
        if ":" in host:
            self.address_family = socket.AF_INET6
        try:
            super().__init__((host, port), RunRequestHandler)
        except BaseException:
            self._release()
            raise

    # ---- public

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        shown = f"[{host}]" if ":" in str(host) else host
        return f"http://{shown}:{port}/"

    @property
    def listen_backlog(self) -> int:
        """The listen queue length in effect: Linux silently caps `listen()`'s argument at
        net.core.somaxconn."""
        try:
            cap = int(Path("/proc/sys/net/core/somaxconn").read_text())
        except (OSError, ValueError):
            cap = socket.SOMAXCONN
        return min(self.request_queue_size, cap)

    @property
    def open_connections(self) -> int:
        with self._connections_lock:
            return len(self._connections)

    def count_request(self) -> None:
        with self._count_lock:
            self.requests_served += 1

    def request_stop(self) -> None:
        """Ask `serve_forever` to return; returns at once (safe in a signal handler or in the
        loop thread itself, unlike `shutdown`)."""
        self.stopping = True
        self._wake()

    def shutdown(self) -> None:
        """Stop `serve_forever` (running in another thread) and wait until it has returned."""
        self.request_stop()
        if self._loop_running:
            self._loop_done.wait()

    def serve_forever(self, poll_interval: float = 0.5) -> None:
        self._loop_running = True
        self._loop_done.clear()
        self.socket.setblocking(False)
        idle: dict[_Connection, None] = {}  # parked connections, in the loop thread only
        try:
            with selectors.DefaultSelector() as selector:
                selector.register(self._wake_receive, selectors.EVENT_READ, _WAKE)
                listening = False
                while not self.stopping:
                    # Past max_connections, leave new clients in the kernel's listen queue.
                    want = self.open_connections < self.max_connections
                    if want != listening:
                        if want:
                            selector.register(self.socket, selectors.EVENT_READ, _LISTEN)
                        else:
                            selector.unregister(self.socket)
                        listening = want
                        self._listen_paused = not want
                    while self._returned:
                        connection = self._returned.popleft()
                        try:
                            selector.register(connection.sock, selectors.EVENT_READ, connection)
                        except (ValueError, OSError):  # closed meanwhile: nothing to watch
                            self._close(connection)
                            continue
                        idle[connection] = None
                    now = time.monotonic()
                    timeout = poll_interval
                    if idle:
                        soonest = min(c.deadline for c in idle)
                        timeout = max(0.0, min(timeout, soonest - now))
                    for key, _ in selector.select(timeout):
                        if key.data is _WAKE:
                            self._drain_wake()
                        elif key.data is _LISTEN:
                            self._accept(selector, idle)
                        elif key.data in idle:
                            connection = key.data
                            selector.unregister(connection.sock)
                            del idle[connection]
                            self._submit(connection)
                    now = time.monotonic()
                    for connection in [c for c in idle if c.deadline <= now]:
                        selector.unregister(connection.sock)
                        del idle[connection]
                        self._close(connection)
                    self.service_actions()
        finally:
            for connection in list(idle):
                self._close(connection)
            self._loop_running = False
            self._loop_done.set()

    def server_close(self) -> None:
        """Close the listening socket and every connection, and stop the workers. Sockets are
        shut down first, so a worker blocked in a read or write returns at once instead of
        after request_timeout: this is what lets SIGINT/SIGTERM stop `serve` in well under a
        second."""
        self.stopping = True
        super().server_close()
        with self._connections_lock:
            connections = list(self._connections)
        for connection in connections:
            try:
                connection.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._pool.shutdown(wait=True, cancel_futures=True)
        with self._connections_lock:
            connections = list(self._connections)  # those whose work was cancelled or parked
            self._connections.clear()
        for connection in connections:
            connection.close()
        self._returned.clear()
        self._release()

    # ---- internals

    def _release(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        for sock in (self._wake_receive, self._wake_send):
            sock.close()

    def _wake(self) -> None:
        try:
            self._wake_send.send(b"\0")
        except OSError:  # buffer full (already awake) or closed (stopped)
            pass

    def _drain_wake(self) -> None:
        try:
            while self._wake_receive.recv(4096):
                pass
        except OSError:
            pass

    def _accept(self, selector, idle: dict) -> None:
        deadline = time.monotonic() + self.idle_timeout
        for _ in range(64):  # take a burst at once, but let the loop breathe
            if self.open_connections >= self.max_connections:
                return
            try:
                sock, address = self.socket.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as error:  # e.g. EMFILE: keep serving who we have
                self._log(f"accept failed: {error}")
                return
            try:
                connection = _Connection(self, sock, address)
            except OSError:
                sock.close()
                continue
            with self._connections_lock:
                self._connections.add(connection)
            # Usually the request is already there: a worker serves it at once. If not, the
            # worker parks the connection in the selector, like an idle one, so a client
            # that connects and says nothing holds no worker.
            connection.deadline = deadline
            self._submit(connection, fresh=True)

    def _submit(self, connection: _Connection, fresh: bool = False) -> None:
        try:
            self._pool.submit(self._serve_connection, connection, fresh)
        except RuntimeError:  # the pool is shut down: we are stopping
            self._close(connection)

    def _serve_connection(self, connection: _Connection, fresh: bool = False) -> None:
        """Serve the requests the connection has ready, then park it (or close it). A `fresh`
        connection (just accepted) may have sent nothing yet: then it is parked at once."""
        handler = connection.handler
        sock = connection.sock
        try:
            if fresh:
                sock.settimeout(0)
                try:
                    first = sock.recv(1, socket.MSG_PEEK)
                except BlockingIOError:
                    self._returned.append(connection)  # keeps the accept-time deadline
                    self._wake()
                    return
                if not first:  # closed without a word (a browser's unused preconnect): no log
                    self._close(connection)
                    return
            sock.settimeout(self.request_timeout)
            while not self.stopping:
                handler.requestline = ""
                handler.handle_one_request()
                if handler.close_connection or self.stopping:
                    break
                # Another request already buffered (pipelining)? A non-blocking peek reads
                # what has arrived without waiting; the selector would not see buffered bytes.
                sock.settimeout(0)
                try:
                    pending = handler.rfile.peek(1)
                finally:
                    sock.settimeout(self.request_timeout)
                if not pending:
                    connection.deadline = time.monotonic() + self.idle_timeout
                    # If we are stopping, the loop may be gone; server_close closes it then.
                    self._returned.append(connection)
                    self._wake()
                    return
        except HANGUP_ERRORS as error:
            if not self.stopping:
                doing = (f"during {handler.requestline!r}" if handler.requestline
                         else "between requests")
                what = (f"client stalled {doing}; dropped after {self.request_timeout:g} s"
                        if isinstance(error, TimeoutError) else
                        f"client hung up {doing} ({type(error).__name__})")
                self._log(f"{connection.address[0]} - {what}")
        except OSError as error:
            if not self.stopping:
                self._log(f"{connection.address[0]} - connection error: {error}")
        except Exception:  # noqa: BLE001 - a bug of ours: log its traceback, keep serving
            self.handle_error(sock, connection.address)
        self._close(connection)

    def _close(self, connection: _Connection) -> None:
        with self._connections_lock:
            self._connections.discard(connection)
        connection.close()
        if self._listen_paused and not self.stopping:
            self._wake()  # the loop waits to listen again (it was at max_connections)

    def _log(self, line: str) -> None:
        if not self.quiet:
            sys.stderr.write(line + "\n")


def make_server(directory, host: str = "127.0.0.1", port: int = 8000,
                quiet: bool = False, **options) -> RunServer:
    """Bind the server (not yet serving). `options` go to RunServer (workers, idle_timeout,
    request_timeout, max_connections, allowed_hosts). Raises ServeError with a one-line reason."""
    root = Path(directory).expanduser()
    if not root.is_dir():
        raise ServeError(f"not a directory: {root}")
    if not (0 <= int(port) <= 65535):
        raise ServeError(f"bad --port {port}: use 0..65535")
    try:
        return RunServer(root.resolve(), host, int(port), quiet=quiet, **options)
    except PermissionError as error:
        raise ServeError(f"cannot listen on {host}:{port}: permission denied "
                         "(ports below 1024 need privileges; try --port 8000)") from error
    except OSError as error:
        if error.errno in (98, 48, 10048):  # EADDRINUSE on Linux, macOS, Windows
            raise ServeError(f"port {port} on {host} is already in use; choose another with "
                             "--port (or --port 0 for any free port)") from error
        raise ServeError(f"cannot listen on {host}:{port}: {error.strerror or error}") from error


def start_server(directory, host: str = "127.0.0.1", port: int = 0,
                 quiet: bool = True, **options) -> tuple[RunServer, threading.Thread]:
    """Serve in a background thread (for tests and tools). Stop it with
    `server.shutdown(); server.server_close()`; port 0 picks a free port (`server.url`)."""
    server = make_server(directory, host, port, quiet=quiet, **options)
    # Marked running before the thread starts, so that a shutdown() right away waits for it.
    server._loop_running = True
    server._loop_done.clear()
    thread = threading.Thread(target=server.serve_forever, name="run-server", daemon=True)
    thread.start()
    return server, thread
