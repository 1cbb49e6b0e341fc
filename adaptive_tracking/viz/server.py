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

Serving: the server binds 127.0.0.1 by default. An asyncio event loop holds every connection
and reads each request's head within a whole-request deadline (408 after `request_timeout`,
10 s by default) and size limits (414 for a request line over 8190 bytes, 431 for headers over
32 KiB); a bounded pool of worker threads computes the responses from complete heads, so no
number of slow or idle clients delays anyone else (`viz.http_loop`; the limits for users are in
docs/guide/serve.md). Every malformed or oversized path is answered (400, 403, 404, 414) and
every log line is cut to a bounded length. `request_stop()` (signal-safe) ends
`serve_forever`, which closes every connection; `server_close()` then stops the workers.

This module is long because the run browser's pages (index, run pages, cache) and the request
handler that checks and serves paths change together when a page needs a new header.
"""

from __future__ import annotations

import collections
import errno
import html
import io
import ipaddress
import json
import mimetypes
import os
import socket
import threading
import urllib.parse
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler
from pathlib import Path

from adaptive_tracking.io import formatting
from adaptive_tracking.exceptions import ServeError
from adaptive_tracking.viz import study_page
from adaptive_tracking.viz.http_loop import LoopServer, Response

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
NAME_MAX = 255  # bytes of one file name on Linux, macOS and Windows filesystems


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


class RunRequestHandler(BaseHTTPRequestHandler):
    """GET/HEAD only; see the module docstring for what is served. One handler answers one
    complete request head in a worker thread: `rfile` holds the head (read by the event loop,
    `viz.http_loop`), `wfile` collects the response, and a large file is left open in
    `pending_file` for the loop to send. The handler never touches the socket."""

    server_version = "adaptive-tracking-serve"
    protocol_version = "HTTP/1.1"
    # The stdlib's default, HTTP/0.9, answers a malformed request line without a status line
    # (a bare HTML page); nobody speaks 0.9 any more, so errors get a real status line.
    default_request_version = "HTTP/1.0"

    @classmethod
    def answer(cls, server: RunServer, head: bytes, address) -> Response:
        """The response to one request head (the standard library's parser reads it)."""
        # Built without __init__, which would read requests from a socket to the end.
        handler = cls.__new__(cls)
        handler.server, handler.client_address = server, address
        handler.request = handler.connection = None
        handler.rfile, handler.wfile = io.BytesIO(head), io.BytesIO()
        handler.close_connection = True
        handler.requestline = ""
        handler.pending_file, handler.pending_size = None, 0
        try:
            handler.handle_one_request()
        except BaseException:
            if handler.pending_file is not None:
                handler.pending_file.close()
            raise
        return Response(handler.wfile.getvalue(), close=handler.close_connection,
                        request_line=handler.requestline, file=handler.pending_file,
                        file_size=handler.pending_size)

    @property
    def root(self) -> Path:
        return self.server.root  # type: ignore[attr-defined]

    def log_message(self, format: str, *args) -> None:
        self.server.log(f"{self.address_string()} - {format % args}")  # type: ignore[attr-defined]

    def parse_request(self) -> bool:
        if not self.raw_requestline.strip():  # the stdlib answers nothing to a blank line
            self.command, self.request_version = None, self.default_request_version
            self.requestline = ""
            self.send_error(400, "empty request line")
            return False
        return super().parse_request()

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
            self.close_connection = True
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
        self.end_headers()
        if not head:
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
        if self.headers.get("Transfer-Encoding") or self.headers.get(
                "Content-Length", "0").strip() not in ("", "0"):
            # A GET with a body: its bytes would be read as the next request; not reused.
            self.close_connection = True
        refused = self._check_host()
        if refused:
            return self._error(*refused, head)
        # Not urlsplit: it would read "//etc/passwd" as a host name plus "/passwd".
        raw = self.path.split("?", 1)[0].split("#", 1)[0]
        try:
            # The stdlib decodes the request line as Latin-1: undo that for bytes a client
            # sent unescaped (curl sends UTF-8 as typed), then decode the %-escapes.
            decoded = urllib.parse.unquote(raw.encode("latin-1").decode("utf-8"),
                                           errors="strict")
        except UnicodeError:
            return self._error(400, "the path is not valid UTF-8", head)
        if not decoded.startswith("/"):
            return self._error(400, "the path must start with /", head)
        relative = decoded.removeprefix("/")
        segments = [s for s in relative.split("/") if s != ""]
        if (decoded.startswith("//") or "\\" in decoded
                or "\x00" in decoded or any(s in (".", "..") for s in segments)):
            return self._error(403, "path outside the served directory", head)
        if any(s.startswith(".") for s in segments):
            return self._error(404, "not found", head)
        if any(len(os.fsencode(s)) > NAME_MAX for s in segments):
            return self._error(404, f"not found (a path segment is longer than {NAME_MAX} "
                               "bytes: no file has such a name)", head)
        try:
            self._serve_path(raw, decoded, segments, head)
        except OSError as error:  # e.g. a path longer than the filesystem takes
            status = 403 if isinstance(error, PermissionError) else 404
            name = errno.errorcode.get(error.errno or 0, type(error).__name__)
            self.log_message("cannot read %s (%s)", decoded, name)
            self._error(status, f"{HTTPStatus(status).phrase.lower()} ({name})", head)

    def _serve_path(self, raw: str, decoded: str, segments: list[str], head: bool) -> None:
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
        try:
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
            self.end_headers()
            if small or head:
                self.wfile.write(body)
            else:
                # The loop sends it with sendfile (the kernel copies the file); this handle
                # is its to close.
                self.pending_file, self.pending_size, handle = handle, size, None
        finally:
            if handle is not None:
                handle.close()


def _run_page_bytes(root: Path, folder: Path) -> bytes | None:
    run = next((r for r in find_runs(folder) if r.path == ""), None)
    if run is None:
        return None
    run.path = folder.relative_to(root).as_posix()
    return run_page(run).encode()


class RunServer(LoopServer):
    """The run browser's HTTP server over `root`; `url` is where it listens.

    The connections are held by an event loop (`viz.http_loop.LoopServer`: whole-request
    deadline `request_timeout`, idle timeout `idle_timeout`, size limits, at most
    `max_connections` with the longest-idle evicted for a newcomer, listen backlog 512);
    `workers` threads compute the responses (`RunRequestHandler`). Why not the stdlib's
    ThreadingHTTPServer: its backlog of 5 overflows in a burst, it starts a thread per
    connection without bound, and any client that sends slowly or not at all holds its thread
    (issue 11, issue 20)."""

    def __init__(self, root: Path, host: str, port: int, quiet: bool = False, *,
                 allowed_hosts=(), **options) -> None:
        self.root = root
        self.host_policy = HostPolicy.for_bind(host, allowed_hosts)
        self.pages = PageCache()
        super().__init__(host, port, quiet, **options)

    def handle_request(self, head: bytes, address) -> Response:
        return RunRequestHandler.answer(self, head, address)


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
