"""The run browser (`serve`) and the live view's meshcat server: index and files, refusal of
anything outside the served directory, concurrency, port-taken message, Ctrl-C, loopback-only
binding, and that every server a test starts is stopped."""

from __future__ import annotations

import http.client
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from adaptive_tracking import robots
from adaptive_tracking.cli import main as cli_main
from adaptive_tracking.exceptions import ServeError
from adaptive_tracking.server import find_runs, make_server, start_server
from viz_fixtures import synthetic_run, write_run_folder


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory):
    base = tmp_path_factory.mktemp("served")
    root = base / "runs"
    write_run_folder(root / "case1",
                     [synthetic_run("space_robot_2link", "ABTTC", duration=1.0)])
    write_run_folder(root / "bench" / "panda-abttc",
                     metrics={"controller": "abttc", "rms_error_tail": 0.00031,
                              "settle_time_1cm": 0.8, "settle_time_1mm": 2.5,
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
    row = re.search(r"<td>ajac</td>(.*?)</tr>", page, re.S).group(1)
    assert 'class="num bad">yes' in row  # AJAC diverged, flagged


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
        except Exception as error:  # collected and asserted below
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


def test_serve_command_stops_cleanly_on_ctrl_c(runs_dir):
    process = subprocess.Popen(
        [sys.executable, "-m", "adaptive_tracking", "serve", str(runs_dir), "--port", "0",
         "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = process.stdout.readline()
        url = re.search(r"http://127\.0\.0\.1:\d+/", line).group(0)
        assert "2 run(s)" in line
        with urllib.request.urlopen(url, timeout=10) as response:
            assert response.status == 200
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=10) == 0
        assert "stopped" in process.stderr.read()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    with pytest.raises(OSError):
        urllib.request.urlopen(url, timeout=2)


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
    with pytest.raises(RuntimeError, match="boom"):
        with LiveView(spec, quiet=True) as view:
            pid = view.server_pid
            raise RuntimeError("boom")
    assert not _alive(pid)


def test_live_view_stops_its_server_when_the_command_is_terminated(tmp_path):
    script = (
        "import sys, time\n"
        "from adaptive_tracking import robots\n"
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
