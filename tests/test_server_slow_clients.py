"""Issue 20's serve rows: slow, idle and malformed clients against the run browser.

- With 100 clients each sending one byte a second (and 20 that request a large file and never
  read it) connected, a normal request is answered within a second.
- A request whose head trickles in past the whole-request deadline gets 408 and is closed,
  however steadily its bytes arrive (the old server only timed out each read).
- At max_connections, a newcomer is let in by closing the connection stuck longest.
- Every malformed or oversized path or request line gets an HTTP status (a 300-character path
  segment used to get none), 414 for an over-long request line, 431 for oversized headers.
- Log lines stay bounded however long the URL.

All clients are on loopback, every loop is bounded in time, and every socket and server a test
opens is closed (`serving`, `SlowClients`)."""

from __future__ import annotations

import contextlib
import http.client
import selectors
import socket
import statistics
import threading
import time

import pytest
from viz_fixtures import serving, write_run_folder

from adaptive_tracking.viz.http_loop import MAX_LOG_LINE

SLOW_PREFIX = b"GET / HTTP/1.1\r\nHost: localhost\r\nX-Slow: "


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("slow") / "runs"
    write_run_folder(root / "case1")
    (root / "case1" / "big.npz").write_bytes(b"\0" * (8 << 20))  # sent with sendfile
    return root


class SlowClients:
    """`count` loopback connections, each sending one more byte of a request that never ends
    every `interval` s (from one thread), for at most `limit` s; closed on exit."""

    def __init__(self, address, count: int, interval: float = 1.0, limit: float = 30.0) -> None:
        self.address, self.count, self.interval, self.limit = address, count, interval, limit
        self.sockets: list[socket.socket] = []
        self.rounds = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._dribble, name="slow-clients")

    def __enter__(self) -> SlowClients:
        try:
            for _ in range(self.count):
                self.sockets.append(socket.create_connection(self.address, timeout=5))
            self._thread.start()
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10)
        for sock in self.sockets:
            sock.close()

    def _dribble(self) -> None:
        end = time.monotonic() + self.limit
        position, alive = 0, list(self.sockets)
        while alive and time.monotonic() < end and not self._stop.is_set():
            byte = SLOW_PREFIX[position:position + 1] or b"a"
            for sock in list(alive):
                try:
                    sock.send(byte)
                except OSError:  # closed by the server (evicted, or past its deadline)
                    alive.remove(sock)
            position += 1
            self.rounds += 1
            self._stop.wait(self.interval)

    def wait_rounds(self, rounds: int, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while self.rounds < rounds and time.monotonic() < deadline:
            time.sleep(0.02)
        assert self.rounds >= rounds, "the slow clients did not get going"


class Unread:
    """`count` connections that each request a large file and never read the response."""

    def __init__(self, address, count: int, path: str) -> None:
        self.sockets = []
        for _ in range(count):
            sock = socket.create_connection(address, timeout=5)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            sock.sendall(f"GET {path} HTTP/1.1\r\nHost: localhost\r\n\r\n".encode())
            self.sockets.append(sock)

    def close(self) -> None:
        for sock in self.sockets:
            sock.close()


def timed_get(server, path: str = "/case1/metrics.json", timeout: float = 5.0) -> float:
    """Seconds to fetch `path` on a new connection (a status other than 200 fails)."""
    host, port = server.server_address[:2]
    start = time.perf_counter()
    connection = http.client.HTTPConnection(host, port, timeout=timeout)
    try:
        connection.request("GET", path)
        response = connection.getresponse()
        response.read()
        assert response.status == 200
    finally:
        connection.close()
    return time.perf_counter() - start


def raw_exchange(server, request: bytes, timeout: float = 5.0):
    """Send `request` as is; (status or None if no response, status line and headers)."""
    with socket.create_connection(server.server_address[:2], timeout=timeout) as sock:
        with contextlib.suppress(OSError):  # the server may answer and close before the end
            sock.sendall(request)
        received = b""
        with contextlib.suppress(OSError):
            while b"\r\n\r\n" not in received and (chunk := sock.recv(65536)):
                received += chunk
    if not received.startswith(b"HTTP/1."):
        return None, received
    return int(received.split(b" ", 2)[1]), received.split(b"\r\n\r\n", 1)[0]


def test_a_normal_request_is_answered_within_a_second_with_100_slow_clients(runs_dir):
    with serving(runs_dir) as server:
        address = server.server_address[:2]
        with SlowClients(address, 100) as slow:
            unread = Unread(address, 20, "/case1/big.npz")
            try:
                # Two bytes each: every slow client is inside its request (the old server then
                # had each of its 16 workers blocked on one of them, the others queued).
                slow.wait_rounds(2)
                latencies = [timed_get(server, path)
                             for path in ["/case1/metrics.json", "/", "/case1/"] * 3]
                assert server.open_connections >= 100  # they were all still there
            finally:
                unread.close()
    median = statistics.median(latencies)
    print(f"100 slow clients + 20 non-reading: median {median * 1000:.0f} ms, "
          f"max {max(latencies) * 1000:.0f} ms over {len(latencies)} requests")
    assert median < 1.0, latencies
    assert max(latencies) <= 2.0, latencies  # the goal is 1 s; slack for a shared machine


def test_a_request_trickling_in_past_the_deadline_gets_408_and_is_closed(runs_dir):
    with serving(runs_dir, request_timeout=1.0, idle_timeout=30.0) as server, \
            socket.create_connection(server.server_address[:2], timeout=5) as sock, \
            selectors.DefaultSelector() as selector:
        selector.register(sock, selectors.EVENT_READ)
        start = time.monotonic()
        sock.send(SLOW_PREFIX)
        # A byte every 0.1 s: no single read ever waits long, but the request never ends.
        while not selector.select(0.1) and time.monotonic() - start < 5.0:
            sock.send(b"a")
        answered = time.monotonic() - start
        with sock.makefile("rb") as stream:
            status_line = stream.readline()
            head = stream.read()  # to EOF: the server closes after the answer
    assert status_line.startswith(b"HTTP/1.1 408"), (status_line, answered)
    assert b"Connection: close" in head and b"not complete within 1 s" in head
    assert 0.9 <= answered < 3.0, answered


def test_at_max_connections_a_newcomer_gets_in(runs_dir):
    with serving(runs_dir, max_connections=8) as server:
        with SlowClients(server.server_address[:2], 8, interval=0.5) as slow:
            slow.wait_rounds(2)
            assert server.open_connections == 8
            # The old server stopped accepting at its limit: this waited in the listen queue.
            assert timed_get(server) < 2.0
            assert server.open_connections <= 8


LONG = 70_000


@pytest.mark.parametrize("request_bytes, expected", [
    (b"GET /" + b"a" * 300 + b" HTTP/1.1\r\nHost: localhost\r\n\r\n", 404),
    (b"GET /case1/" + b"b" * 300 + b".png HTTP/1.1\r\nHost: localhost\r\n\r\n", 404),
    (b"GET /" + b"a" * 4000 + b" HTTP/1.1\r\nHost: localhost\r\n\r\n", 404),
    (b"GET /" + b"a/" * 3000 + b" HTTP/1.1\r\nHost: localhost\r\n\r\n", 404),  # > PATH_MAX
    (b"GET /" + "é".encode() * 200 + b" HTTP/1.1\r\nHost: localhost\r\n\r\n", 404),  # raw
    (b"GET /\xff\xfe HTTP/1.1\r\nHost: localhost\r\n\r\n", 400),  # not UTF-8
    (b"GET /" + b"%C3%A9" * 200 + b" HTTP/1.1\r\nHost: localhost\r\n\r\n", 404),  # 400 bytes
    (b"GET /" + b"a" * 10_000 + b" HTTP/1.1\r\nHost: localhost\r\n\r\n", 414),
    (b"GET /" + b"a" * LONG + b" HTTP/1.1\r\nHost: localhost\r\n\r\n", 414),
    (b"GET /?" + b"q" * 9000 + b" HTTP/1.1\r\nHost: localhost\r\n\r\n", 414),
    (b"GET / HTTP/1.1\r\nHost: localhost\r\nX-Big: " + b"h" * 40_000 + b"\r\n\r\n", 431),
    (b"GET / HTTP/1.1\r\nHost: localhost\r\n" + b"X-A: b\r\n" * 101 + b"\r\n", 431),
    (b" \r\n\r\n", 400),
    (b"GET relative/path HTTP/1.1\r\nHost: localhost\r\n\r\n", 400),
    (b"GET / HTTP/1.1 extra\r\nHost: localhost\r\n\r\n", 400),
    (b"GET / HTTP/x.y\r\nHost: localhost\r\n\r\n", 400),
    (b"GET / HTTP/2.0\r\nHost: localhost\r\n\r\n", 505),
    (b"BREW / HTTP/1.1\r\nHost: localhost\r\n\r\n", 501),
], ids=["segment-300", "file-300", "segment-4000", "path-6000", "raw-utf8", "raw-latin1",
        "encoded-400",
        "url-10000", "url-70000", "query-9000", "header-40k", "headers-101", "blank",
        "relative", "four-words", "bad-version", "http2", "method"])
def test_every_malformed_or_oversized_request_gets_a_status(runs_dir, request_bytes, expected):
    with serving(runs_dir) as server:
        status, received = raw_exchange(server, request_bytes)
        assert status == expected, received[:300]
        assert timed_get(server) < 5.0  # and the server still serves


def test_log_lines_are_bounded(runs_dir, capsys):
    requests = [b"GET /" + b"a" * n + b" HTTP/1.1\r\nHost: localhost\r\n\r\n"
                for n in (300, 5000, 60_000, LONG)]
    requests.append(b"GET /" + b"x" * 3000 + b" HTTP/1.1\r\nHost: " + b"e" * 3000 + b"\r\n\r\n")
    with serving(runs_dir, quiet=False) as server:
        statuses = [raw_exchange(server, request)[0] for request in requests]
    assert statuses == [404, 404, 414, 414, 403]
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) >= len(requests), lines
    too_long = [len(line) for line in lines if len(line) > MAX_LOG_LINE]
    assert not too_long, too_long
    assert sum(" 414 " in line or "414 Request" in line for line in lines) >= 2
    assert "Traceback" not in "\n".join(lines)
