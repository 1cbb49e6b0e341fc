"""The run browser (`serve`) and the live view's meshcat server: index and files, refusal of
anything outside the served directory, concurrency, port-taken message, loopback-only binding,
and that every server a test starts is stopped.

Issue 11's serve rows, each checked structurally rather than against wall-clock limits (the
machine is shared): a burst of 200 connections fits the listen queue; 200 concurrent requests
are all answered while the worker threads stay bounded; idle connections are closed by the
server and hold no thread; a client that hangs up is one log line; the Host header is checked
against DNS rebinding; SIGINT/SIGTERM stop `serve` (exit 130/143) repeatedly, with no process
left behind. Numbers on the pages are rounded for people."""

from __future__ import annotations

import asyncio
import http.client
import json
import os
import re
import selectors
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from viz_fixtures import serving, synthetic_run, write_run_folder

from adaptive_tracking.model import robots
from adaptive_tracking.cli import main as cli_main
from adaptive_tracking.exceptions import ServeError
from adaptive_tracking.viz.server import find_runs, make_server, start_server


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory):
    base = tmp_path_factory.mktemp("served")
    root = base / "runs"
    write_run_folder(root / "case1",
                     [synthetic_run("space_robot_2link", "ABTTC", duration=1.0)])
    write_run_folder(root / "bench" / "panda-abttc",
                     metrics={"controller": "abttc", "rms_error_tail": 0.00031,
                              "settle_time_1cm": 0.0, "settle_time_1mm": 0.9400000000000001,
                              "max_torque": 41.0, "diverged": False, "wall_time_s": 3.2})
    (root / "notes").mkdir()  # a folder that is not a run
    (root / "notes" / "todo.txt").write_text("not a run")
    (root / ".hidden").mkdir()
    (root / ".hidden" / "metrics.json").write_text("{}")
    secret = base / "secret.txt"
    secret.write_text("TOP SECRET")
    (root / "case1" / "link_out.txt").symlink_to(secret)
    (root / "escape").symlink_to(base, target_is_directory=True)
    (root / "case1" / "link_in.png").symlink_to(root / "case1" / "path.png")
    return root


@pytest.fixture(scope="module")
def server(runs_dir):
    server, thread = start_server(runs_dir, port=0)
    yield server
    server.shutdown()
    server.server_close()
    thread.join(timeout=5)
    assert not thread.is_alive()


def _get(server, raw_path: str, method: str = "GET"):
    """Send the path exactly as given (no client-side normalization)."""
    host, port = server.server_address[:2]
    connection = http.client.HTTPConnection(host, port, timeout=10)
    try:
        connection.putrequest(method, raw_path, skip_accept_encoding=True)
        connection.endheaders()
        response = connection.getresponse()
        return response.status, dict(response.getheaders()), response.read()
    finally:
        connection.close()


def test_binds_loopback_by_default(server, runs_dir):
    assert server.server_address[0] == "127.0.0.1"
    assert server.url.startswith("http://127.0.0.1:")
    from adaptive_tracking.cli import build_parser

    args = build_parser().parse_args(["serve", str(runs_dir)])
    assert (args.host, args.port) == ("127.0.0.1", 8000)


def test_finds_runs_recursively(runs_dir):
    runs = find_runs(runs_dir)
    assert [r.path for r in runs] == ["bench/panda-abttc", "case1"]
    case1 = runs[1]
    assert sorted(case1.controllers) == ["abttc", "ajac"]
    assert case1.replays == ["replay.html"]
    assert case1.figures == ["link_in.png", "path.png"]  # the symlink pointing out is not listed
    assert "link_out.txt" not in case1.others


def test_index_lists_runs_with_key_metrics_and_links(server):
    status, headers, body = _get(server, "/")
    assert status == 200 and headers["Content-Type"].startswith("text/html")
    page = body.decode()
    assert "case1" in page and "bench/panda-abttc" in page and "notes" not in page
    assert ".hidden" not in page
    assert 'href="/case1/replay.html"' in page and 'href="/case1/path.png"' in page
    assert 'href="/case1/metrics.json"' in page
    assert "0.21 mm" in page and "12.3 mm" in page and "0.31 mm" in page  # rms_error_tail
    assert "4.2 s" in page and "88 N m" in page and "3.2 s" in page
    row = re.search(r"<td>ajac</td>(.*?)</tr>", page, re.DOTALL).group(1)
    assert 'class="num bad">yes' in row  # AJAC diverged, flagged
    assert ">not reached<" in row  # settle_time_1mm None: still above 1 mm at the end
    bench = re.search(r"<td>abttc</td>(.*?)</tr>", page.split("bench/panda-abttc", 1)[1],
                      re.DOTALL)
    assert ">from the start<" in bench.group(1)  # settle_time_1cm 0.0: never above 1 cm
    assert ">0.94 s<" in bench.group(1) and "0.9400000000000001" not in page


def test_files_are_served_with_their_content_types(server, runs_dir):
    for path, kind in (("/case1/replay.html", "text/html"), ("/case1/path.png", "image/png"),
                       ("/case1/metrics.json", "application/json"),
                       ("/case1/link_in.png", "image/png")):
        status, headers, body = _get(server, path)
        assert status == 200, path
        assert headers["Content-Type"].startswith(kind)
        assert body == (runs_dir / path.lstrip("/")).read_bytes()
        assert int(headers["Content-Length"]) == len(body)
    assert json.loads(_get(server, "/case1/metrics.json")[2])["ajac"]["diverged"] is True
    status, headers, body = _get(server, "/case1/replay.html", method="HEAD")
    assert status == 200 and body == b"" and int(headers["Content-Length"]) > 1000
    status, _, body = _get(server, "/case1/")
    assert status == 200 and b'<img src="/case1/path.png"' in body


@pytest.mark.parametrize("raw_path, allowed", [
    ("/../secret.txt", (403,)),
    ("/case1/../../secret.txt", (403,)),
    ("/%2e%2e/secret.txt", (403,)),
    ("/case1/..%2f..%2fsecret.txt", (403,)),
    ("/%2E%2E%2Fsecret.txt", (403,)),
    ("//etc/passwd", (403, 404)),             # http.server itself folds it to /etc/passwd
    ("/%2Fetc%2Fpasswd", (403,)),
    ("/case1/%00metrics.json", (403,)),
    ("/case1\\..\\..\\secret.txt", (403,)),
    ("/case1/link_out.txt", (403,)),          # symlink to a file outside
    ("/escape/secret.txt", (403,)),           # symlinked folder leading outside
    ("/.hidden/metrics.json", (404,)),
    ("/%252e%252e/secret.txt", (404,)),       # double encoding is just a strange name
])
def test_paths_outside_the_directory_are_refused(server, raw_path, allowed):
    status, _, body = _get(server, raw_path)
    assert status in allowed, (raw_path, status)
    assert b"TOP SECRET" not in body


def test_missing_runs_and_files_are_404(server):
    assert _get(server, "/nope/")[0] == 404
    assert _get(server, "/case1/nope.png")[0] == 404
    assert _get(server, "/notes/")[0] == 404  # a folder without metrics.json is no run
    status, headers, _ = _get(server, "/case1")
    assert status == 301 and headers["Location"] == "/case1/"


def test_concurrent_requests(server, runs_dir):
    expected = (runs_dir / "case1" / "replay.html").read_bytes()
    results, errors = [], []

    def fetch(path):
        try:
            with urllib.request.urlopen(server.url.rstrip("/") + path, timeout=20) as response:
                results.append((path, response.status, response.read()))
        except Exception as error:  # noqa: BLE001 - collected and asserted below
            errors.append(error)

    paths = ["/case1/replay.html", "/", "/case1/path.png", "/case1/metrics.json"] * 5
    threads = [threading.Thread(target=fetch, args=(p,)) for p in paths]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=30)
    assert not errors
    assert len(results) == 20 and all(status == 200 for _, status, _ in results)
    assert all(body == expected for path, _, body in results if path == "/case1/replay.html")


def test_port_taken_gives_one_clear_line(runs_dir, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ServeError, match=f"port {port} on 127.0.0.1 is already in use"):
            make_server(runs_dir, port=port)
        assert cli_main(["serve", str(runs_dir), "--port", str(port)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already in use" in err[0] and "Traceback" not in err[0]


def test_not_a_directory(tmp_path):
    with pytest.raises(ServeError, match="not a directory"):
        make_server(tmp_path / "missing", port=0)


# --------------------------------------------------------------------------- load, idle, hang-ups


def _read_response(stream):
    """(status, headers with lower-case names, body) of one response read from `stream`."""
    status_line = stream.readline()
    if not status_line:
        raise ConnectionError("connection closed before a response")
    status = int(status_line.split()[1])
    headers = {}
    while True:
        line = stream.readline().decode("latin-1").rstrip("\r\n")
        if not line:
            break
        name, _, value = line.partition(":")
        headers[name.strip().lower()] = value.strip()
    body = stream.read(int(headers.get("content-length", 0)))
    return status, headers, body


def _exchange(server, request: str):
    """Send `request` verbatim on a new connection; the first response."""
    with socket.create_connection(server.server_address[:2], timeout=10) as sock:
        sock.sendall(request.encode("latin-1"))
        with sock.makefile("rb") as stream:
            return _read_response(stream)


def _closed_by_peer(sock: socket.socket) -> bool:
    try:
        return sock.recv(1) == b""
    except ConnectionResetError:
        return True


def test_a_burst_of_200_connections_fits_the_listen_queue(runs_dir):
    # Nobody accepts (serve_forever is not running): every connection the kernel completes
    # waits in the listen queue. With the stdlib's backlog of 5, the other SYNs were dropped
    # and those clients waited out retransmits of 1, 3, 7... s (the 6.7-28 s tails).
    server = make_server(runs_dir, port=0, quiet=True)
    clients = []
    try:
        with selectors.DefaultSelector() as selector:
            for _ in range(200):
                client = socket.socket()
                client.setblocking(False)
                clients.append(client)
                client.connect_ex(server.server_address[:2])
                selector.register(client, selectors.EVENT_WRITE)
            connected, deadline = 0, time.monotonic() + 5.0
            while connected < 200 and time.monotonic() < deadline:
                for key, _ in selector.select(0.2):
                    selector.unregister(key.fileobj)
                    connected += key.fileobj.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) == 0
        assert connected == 200, f"{connected} of 200 connections completed"
        assert server.listen_backlog >= 200, "net.core.somaxconn caps the listen queue below 200"
    finally:
        for client in clients:
            client.close()
        server.server_close()


def test_cached_pages_follow_the_directory(tmp_path):
    # The index and run pages are cached while the tree is unchanged: a new run, a rewritten
    # metrics.json and a new file must show at once.
    root = tmp_path / "runs"
    write_run_folder(root / "a", metrics={"rms_error_tail": 0.001})
    with serving(root) as server:
        assert b"1 mm" in _get(server, "/")[2] and b"/b/" not in _get(server, "/")[2]
        write_run_folder(root / "b", metrics={"rms_error_tail": 0.002})
        assert b'href="/b/"' in _get(server, "/")[2]
        (root / "a" / "metrics.json").write_text(json.dumps({"rms_error_tail": 0.0042}))
        page = _get(server, "/")[2]
        assert b"4.2 mm" in page and b">1 mm<" not in page
        assert b"extra.txt" not in _get(server, "/a/")[2]
        (root / "a" / "extra.txt").write_text("x")
        assert b"extra.txt" in _get(server, "/a/")[2]
        assert b"extra.txt" in _get(server, "/")[2]


def test_a_metrics_json_linking_outside_is_not_read(tmp_path):
    outside = tmp_path / "private.json"
    outside.write_text(json.dumps({"rms_error_tail": 0.0777}))
    (tmp_path / "runs" / "sneaky").mkdir(parents=True)
    (tmp_path / "runs" / "sneaky" / "metrics.json").symlink_to(outside)
    [run] = find_runs(tmp_path / "runs")
    assert run.controllers == {} and "outside the served directory" in run.error
    with serving(tmp_path / "runs") as server:
        page = _get(server, "/")[2]
        assert b"outside the served directory" in page and b"77.7 mm" not in page


def test_200_concurrent_requests_are_all_answered_by_a_bounded_pool(runs_dir):
    paths = ["/", "/case1/replay.html", "/case1/path.png", "/case1/metrics.json"] * 50
    expected = {p: (runs_dir / p.lstrip("/")).read_bytes() for p in paths if p != "/"}
    with serving(runs_dir) as server:
        host, port = server.server_address[:2]
        pool_size = getattr(server, "workers", 16)
        peak, sampling = [0], [True]
        # Threads other than asyncio's resolver (unused: the host is numeric) are the server's.
        count = lambda: sum(not t.name.startswith("asyncio") for t in threading.enumerate())
        baseline = count() + 1  # + the sampler

        def sample():
            while sampling[0]:
                peak[0] = max(peak[0], count())
                time.sleep(0.002)

        async def fetch(path):
            start = time.perf_counter()
            reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port), 60)
            try:
                writer.write(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
                             "Connection: close\r\n\r\n".encode())
                data = await asyncio.wait_for(reader.read(), 60)  # to EOF: the server closes
            finally:
                writer.close()
            return path, time.perf_counter() - start, data

        async def crowd():
            return await asyncio.gather(*(fetch(p) for p in paths), return_exceptions=True)

        sampler = threading.Thread(target=sample)
        sampler.start()
        try:
            results = asyncio.run(crowd())
        finally:
            sampling[0] = False
            sampler.join()
    errors = [r for r in results if isinstance(r, BaseException)]
    assert not errors, errors[:3]
    for path, _, data in results:
        head, _, body = data.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 200"), (path, head[:80])
        if path != "/":
            assert body == expected[path]
    latencies = sorted(r[1] for r in results)
    print(f"200 concurrent: median {latencies[100] * 1000:.0f} ms, "
          f"max {latencies[-1] * 1000:.0f} ms")
    # A thread per connection would reach ~200 here; the pool stays at its size.
    assert peak[0] - baseline <= pool_size + 1, (peak[0], baseline, pool_size)


def test_idle_connections_are_closed_by_the_server_and_hold_no_thread(runs_dir):
    with serving(runs_dir, idle_timeout=0.5, workers=4) as server:
        address = server.server_address[:2]
        silent = [socket.create_connection(address, timeout=10) for _ in range(25)]
        kept = []
        for _ in range(25):  # one keep-alive request each, then idle
            sock = socket.create_connection(address, timeout=10)
            sock.sendall(b"GET /case1/metrics.json HTTP/1.1\r\nHost: localhost\r\n\r\n")
            with sock.makefile("rb") as stream:
                status, headers, _ = _read_response(stream)
            assert status == 200 and headers["connection"] == "keep-alive"
            kept.append(sock)
        try:
            # 50 idle connections and 4 workers: a new request is still answered at once.
            with urllib.request.urlopen(server.url + "case1/metrics.json", timeout=10) as r:
                assert r.status == 200
            workers = [t for t in threading.enumerate()
                       if t.name.startswith(server.thread_name_prefix)]
            assert len(workers) <= 4
            open_sockets = set(silent + kept)
            deadline = time.monotonic() + 0.5 + 10.0  # the idle timeout plus generous slack
            with selectors.DefaultSelector() as selector:
                for sock in open_sockets:
                    selector.register(sock, selectors.EVENT_READ)
                while open_sockets and time.monotonic() < deadline:
                    for key, _ in selector.select(0.2):
                        assert _closed_by_peer(key.fileobj)  # nothing but the close arrives
                        selector.unregister(key.fileobj)
                        open_sockets.discard(key.fileobj)
            assert not open_sockets, f"{len(open_sockets)} of 50 idle connections still open"
            deadline = time.monotonic() + 5
            while server.open_connections and time.monotonic() < deadline:
                time.sleep(0.02)
            assert server.open_connections == 0
        finally:
            for sock in silent + kept:
                sock.close()


def test_http11_keeps_the_connection_and_answers_pipelined_requests(runs_dir):
    with serving(runs_dir, idle_timeout=30.0) as server, \
            socket.create_connection(server.server_address[:2], timeout=10) as sock, \
            sock.makefile("rb") as stream:
        request = "GET /case1/metrics.json HTTP/1.1\r\nHost: localhost\r\n\r\n"
        sock.sendall((request + request.replace("metrics.json", "path.png")).encode())
        first, second = _read_response(stream), _read_response(stream)
        assert first[0] == second[0] == 200
        assert json.loads(first[2])["abttc"]["settle_time_1cm"] == 4.2
        assert second[1]["content-type"] == "image/png"
        assert first[1]["connection"] == "keep-alive"
        assert first[1]["keep-alive"] == "timeout=30"
        sock.sendall(b"HEAD / HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")
        status, headers, _ = _read_response(stream)
        assert status == 200 and headers["connection"] == "close"
        assert stream.read() == b""  # closed after the response


def test_http10_closes_after_the_response_unless_asked_to_keep_it(runs_dir):
    with serving(runs_dir, idle_timeout=30.0) as server:
        with socket.create_connection(server.server_address[:2], timeout=10) as sock, \
                sock.makefile("rb") as stream:
            sock.sendall(b"GET /case1/metrics.json HTTP/1.0\r\n\r\n")  # 1.0 may omit Host
            status, headers, _ = _read_response(stream)
            assert status == 200 and headers["connection"] == "close"
            assert stream.read() == b""  # at once, not after the 30 s idle timeout
        with socket.create_connection(server.server_address[:2], timeout=10) as sock, \
                sock.makefile("rb") as stream:
            request = b"GET / HTTP/1.0\r\nHost: 127.0.0.1\r\nConnection: keep-alive\r\n\r\n"
            sock.sendall(request)
            status, headers, _ = _read_response(stream)
            assert status == 200 and headers["connection"] == "keep-alive"
            sock.sendall(request)
            assert _read_response(stream)[0] == 200


def _reset_sigint():
    # See FACTS.md: a child of a non-interactive shell's background job inherits SIGINT
    # ignored; a test that sends SIGINT must start the child with it reset.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_serve(directory, *extra, stderr=subprocess.PIPE):
    process = subprocess.Popen(
        [sys.executable, "-m", "adaptive_tracking", "serve", str(directory), "--port", "0",
         *extra], stdout=subprocess.PIPE, stderr=stderr, text=True,
        preexec_fn=_reset_sigint, start_new_session=True)  # noqa: PLW1509 - only sets SIGINT
    guard = threading.Timer(60, process.kill)  # a serve that never prints cannot hang the test
    guard.start()
    try:
        line = process.stdout.readline()
    finally:
        guard.cancel()
    found = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
    if not found:
        process.kill()
        process.wait()
        raise AssertionError(f"serve did not start: {line!r}")
    return process, found.group(0), int(found.group(1)), line


def _stop(process):
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()


def test_a_client_that_hangs_up_is_one_log_line(tmp_path):
    root = tmp_path / "runs"
    (root / "big").mkdir(parents=True)
    (root / "big" / "metrics.json").write_text(json.dumps({"rms_error_tail": 0.001}))
    with open(root / "big" / "log.npz", "wb") as handle:
        handle.truncate(64 << 20)  # sparse: 64 MB to send, none on disk
    log = tmp_path / "serve.log"
    with open(log, "w") as err:
        process, url, port, _ = _start_serve(root, stderr=err)
        try:
            for _ in range(3):
                with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
                    sock.sendall(b"GET /big/log.npz HTTP/1.1\r\nHost: localhost\r\n\r\n")
                    assert sock.recv(65536).startswith(b"HTTP/1.1 200")
                    # Close with a reset while the server is still sending.
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            deadline = time.monotonic() + 10
            while log.read_text().count("hung up") < 3 and time.monotonic() < deadline:
                time.sleep(0.05)
            with urllib.request.urlopen(url + "big/metrics.json", timeout=10) as response:
                assert response.status == 200  # still serving
            os.killpg(process.pid, signal.SIGTERM)
            process.wait(timeout=10)  # its exit code is test_serve_stops_on_signals_repeatedly's
        finally:
            _stop(process)
            process.stdout.close()
    text = log.read_text()
    assert "Traceback" not in text and "Exception" not in text, text[:2000]
    hung_up = [line for line in text.splitlines() if "hung up" in line]
    assert len(hung_up) == 3, text[:2000]
    assert all("GET /big/log.npz" in line for line in hung_up)


def test_a_stalled_request_gets_408_after_the_request_timeout(runs_dir, capsys):
    with serving(runs_dir, quiet=False, request_timeout=0.3, idle_timeout=30.0) as server:
        with socket.create_connection(server.server_address[:2], timeout=10) as sock, \
                sock.makefile("rb") as stream:
            sock.sendall(b"GET / HTTP/1.1\r\nHost: loc")  # and nothing more
            status, headers, _ = _read_response(stream)  # well before the 10 s timeout here
            assert status == 408 and headers["connection"] == "close"
            assert stream.read() == b""  # and closed
        with urllib.request.urlopen(server.url, timeout=10) as response:
            assert response.status == 200
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert len([line for line in err.splitlines() if "timed out" in line or "stalled" in line]) == 1


# --------------------------------------------------------------------------- Host header


@pytest.mark.parametrize("host, status", [
    ("evil.example", 403),
    ("evil.example:{port}", 403),
    ("127.0.0.1.evil.example", 403),
    ("localhost", 200),
    ("localhost:{port}", 200),
    ("LocalHost.:{port}", 200),
    ("127.0.0.1:{port}", 200),
    ("[::1]:{port}", 200),
    ("::1", 403),                    # a bare IPv6 address is malformed in Host: refused
    (None, 400),                     # HTTP/1.1 requires Host
])
def test_the_host_header_guards_against_dns_rebinding(server, host, status):
    port = server.server_address[1]
    header = "" if host is None else f"Host: {host.format(port=port)}\r\n"
    got, _, body = _exchange(server, f"GET / HTTP/1.1\r\n{header}Connection: close\r\n\r\n")
    assert got == status, (host, got, body[:200])
    if status == 403:
        assert b"DNS rebinding" in body and b"<html" not in body.lower()


def test_two_host_headers_are_refused(server):
    status, _, _ = _exchange(server, "GET / HTTP/1.1\r\nHost: localhost\r\nHost: evil.example\r\n"
                                     "Connection: close\r\n\r\n")
    assert status == 400


def test_host_policy_follows_the_bind_address():
    from adaptive_tracking.viz.server import HostPolicy, host_name

    loopback = HostPolicy.for_bind("127.0.0.1")
    assert loopback.allows("localhost:8000") and loopback.allows("[::1]")
    assert not loopback.allows("192.168.1.5") and not loopback.allows("evil.example")
    # --host 0.0.0.0: other machines come by address or by this machine's name; an address
    # literal cannot be a rebinding attack (that needs a DNS name the attacker controls).
    anywhere = HostPolicy.for_bind("0.0.0.0")
    assert anywhere.allows("192.168.1.5:8000") and anywhere.allows("[fe80::1]:8000")
    assert anywhere.allows(socket.gethostname()) and anywhere.allows("localhost")
    assert not anywhere.allows("evil.example")
    assert HostPolicy.for_bind("::").allows("10.0.0.7")
    named = HostPolicy.for_bind("Box.lan")
    assert named.allows("box.lan:8000") and not named.allows("evil.example")
    assert not HostPolicy.for_bind("192.168.1.5").allows("10.0.0.1")
    assert HostPolicy.for_bind("::1").allows("[::1]:8000")
    extra = HostPolicy.for_bind("127.0.0.1", ["box.local", "[fd00::2]"])
    assert extra.allows("box.local:80") and extra.allows("[fd00::2]")
    with pytest.raises(ServeError, match="--allow-host"):
        HostPolicy.for_bind("127.0.0.1", ["a:b:c"])
    for malformed in ("", ":80", "[::1", "[nope]:80", "a:b:c", "localhost:http", None):
        assert host_name(malformed) is None, malformed


def test_allow_host_extends_the_check(runs_dir):
    from adaptive_tracking.cli import build_parser

    args = build_parser().parse_args(["serve", str(runs_dir), "--allow-host", "box.local",
                                      "--allow-host", "box"])
    assert args.allow_host == ["box.local", "box"]
    with serving(runs_dir, allowed_hosts=args.allow_host) as server:
        request = "GET / HTTP/1.1\r\nHost: {}\r\nConnection: close\r\n\r\n"
        assert _exchange(server, request.format("box.local:8000"))[0] == 200
        assert _exchange(server, request.format("evil.example"))[0] == 403


# --------------------------------------------------------------------------- signals


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_serve_stops_on_signals_repeatedly(runs_dir, signum):
    times = []
    for attempt in range(10):
        process, url, port, line = _start_serve(runs_dir, "--quiet")
        idle = stalled = None
        try:
            assert "2 run(s)" in line
            with urllib.request.urlopen(url, timeout=10) as response:
                assert response.status == 200
            # At the signal: one idle keep-alive connection, one request stalled halfway
            # (its worker blocked in a read that would wait out the request timeout).
            idle = socket.create_connection(("127.0.0.1", port), timeout=10)
            idle.sendall(b"GET /case1/metrics.json HTTP/1.1\r\nHost: localhost\r\n\r\n")
            with idle.makefile("rb") as stream:
                assert _read_response(stream)[0] == 200
            stalled = socket.create_connection(("127.0.0.1", port), timeout=10)
            stalled.sendall(b"GET / HTTP/1.1\r\nHost: loc")
            time.sleep(0.02 * (attempt % 3))  # vary the moment
            start = time.monotonic()
            os.killpg(process.pid, signum)  # as a terminal's Ctrl-C signals the group
            code = process.wait(timeout=15)
            times.append(time.monotonic() - start)
            assert code == 128 + signum
            err = process.stderr.read()
            assert "Traceback" not in err
            assert err.strip().splitlines() == [
                (f"adaptive-tracking serve: stopped on {signal.Signals(signum).name} after 2 "
                 "request(s); all connections closed")]
            assert _closed_by_peer(idle) and _closed_by_peer(stalled)
            with pytest.raises(ProcessLookupError):
                os.killpg(process.pid, 0)  # nothing left in its process group
        finally:
            for sock in (idle, stalled):
                if sock is not None:
                    sock.close()
            _stop(process)
            process.stdout.close()
            process.stderr.close()
    with pytest.raises(OSError):
        urllib.request.urlopen(url, timeout=2)
    print(f"{signal.Signals(signum).name}: exit after {max(times) * 1000:.0f} ms at worst")
    # The bound is loose for a shared machine; waiting out the 10 s request timeout of the
    # stalled request would break it.
    assert max(times) < 5.0, times

# --------------------------------------------------------------------------- live view


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) with a LISTEN socket on `port`."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            address, state = fields[1], fields[3]
            if state == "0A" and int(address.rsplit(":", 1)[1], 16) == port:
                found.append(address.rsplit(":", 1)[0])
    return found


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/stat").exists() and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"


@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="needs Linux /proc/net/tcp")
def test_live_view_binds_loopback_only_and_stops_on_exit():
    from adaptive_tracking.viz.live import LiveView

    spec = robots.resolve_robot("space_robot_2link")
    with LiveView(spec, rate_hz=1000.0, quiet=True) as view:
        pid = view.server_pid
        http_port = int(re.search(r":(\d+)/", view.url).group(1))
        zmq_port = int(view.zmq_url.rsplit(":", 1)[1])
        assert view.url.startswith("http://127.0.0.1:")
        for port in (http_port, zmq_port):
            assert _listening(port) == ["0100007F"], port  # 127.0.0.1, no 0.0.0.0 or ::
        with urllib.request.urlopen(view.url, timeout=10) as response:
            assert response.status == 200 and b"MeshCat" in response.read()
        for k in range(50):
            t = 0.02 * k
            view.observer(t, np.array([0.1 * t, 1.0, -2.0]), np.array([1.0, 0.1 * t]),
                          np.array([1.0, 0.0]))
            time.sleep(0.002)
        assert view.updates >= 2
    assert not _alive(pid)
    assert _listening(http_port) == [] and _listening(zmq_port) == []


def test_live_view_stops_its_server_on_an_exception():
    from adaptive_tracking.viz.live import LiveView

    spec = robots.resolve_robot("space_robot_2link")
    with pytest.raises(RuntimeError, match="boom"), LiveView(spec, quiet=True) as view:
        pid = view.server_pid
        raise RuntimeError("boom")
    assert not _alive(pid)


def test_live_view_stops_its_server_when_the_command_is_terminated(tmp_path):
    script = (
        "import sys, time\n"
        "from adaptive_tracking.model import robots\n"
        "from adaptive_tracking.viz.live import LiveView\n"
        "with LiveView(robots.resolve_robot('space_robot_2link'), quiet=True) as view:\n"
        "    print(view.server_pid, flush=True)\n"
        "    time.sleep(60)\n"
    )
    process = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(process.stdout.readline())
        assert _alive(pid)
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=15) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 5
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(pid)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
