"""Soak test of the run browser (`adaptive-tracking serve`) under concurrent load.

What it is for: checking that `serve` holds a crowd (issue 11) and measuring it. It creates a
temporary directory of fake runs (metrics.json, a figure, a replay-sized HTML file, a log),
starts `serve` on 127.0.0.1, port 0, in a subprocess, then

1. sends one burst of `--burst` simultaneous requests (one connection each) and reports their
   median and worst latency (issue 11: 200 concurrent requests, median below 50 ms);
2. drives it with `--clients` concurrent loopback clients for `--seconds` seconds, each sending
   requests one after another (a new connection per request, or one kept-alive connection with
   `--keep-alive`), and reports requests served, errors and timeouts, latency percentiles
   (p50/p90/p99/max), the server's resident memory at start and end and its thread count.

With `--slow-clients N`, N more connections are open during both phases, each sending one
byte of a never-ending request a second (issue 20: 16 of them used to hold every worker of the
old server, and other requests waited 20-30 s); one that the server closes (408 at its
whole-request deadline) is reopened at once, so N stay connected. The report says how many
408 answers they got.

The server is stopped at the end whatever happens (SIGTERM to its process group, then SIGKILL).
All traffic stays on loopback, and every loop is bounded in time.

    python benchmarks/soak_serve.py [--seconds 60] [--clients 50] [--burst 200]
    python benchmarks/soak_serve.py --slow-clients 100 --clients 1 --seconds 20 --burst 0
    python benchmarks/soak_serve.py --source /path/to/other/checkout   # measure another tree

Numbers depend on the machine and on what else runs on it: say so when you quote them.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


# --------------------------------------------------------------------------- fixture


def _tiny_png() -> bytes:
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    rows = b"".join(b"\x00" + bytes((x * 40 % 256, y * 60 % 256, 128)) * 1
                    for y in range(8) for x in range(1))
    header = struct.pack(">IIBBBBB", 1, 8, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
            + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


def make_runs(root: Path, count: int = 6) -> list[str]:
    """`count` fake runs under root (what the index reads: metrics.json per controller, plus
    files it links); returns the URL paths the clients will request."""
    rng = random.Random(11)
    paths = ["/"]
    for k in range(count):
        folder = root / ("bench" if k % 2 else "") / f"run{k}"
        folder.mkdir(parents=True, exist_ok=True)
        metrics = {
            name: {"settle_time_1cm": rng.uniform(0.5, 5), "settle_time_1mm":
                   None if name == "ajac" else rng.uniform(2, 9),
                   "rms_error_tail": rng.uniform(1e-4, 1e-2),
                   "max_error_tail": rng.uniform(1e-3, 3e-2),
                   "max_torque": rng.uniform(10, 100), "diverged": name == "ajac" and k == 3,
                   "diverged_at": None, "wall_time_s": rng.uniform(1, 5)}
            for name in ("abttc", "ajac")}
        (folder / "metrics.json").write_text(json.dumps(metrics))
        (folder / "path.png").write_bytes(_tiny_png())
        # About the size of a real replay (0.5-1.3 MB in the README); text, not random bytes.
        (folder / "replay.html").write_text("<!DOCTYPE html><p>replay</p>" + "x" * 600_000)
        (folder / "log.npz").write_bytes(os.urandom(100_000))
        relative = folder.relative_to(root).as_posix()
        paths += [f"/{relative}/", f"/{relative}/metrics.json", f"/{relative}/path.png"]
        if k < 2:
            paths.append(f"/{relative}/replay.html")
    return paths


# --------------------------------------------------------------------------- server process


def _reset_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_server(root: Path, source: Path, log) -> tuple[subprocess.Popen, str, int]:
    env = dict(os.environ, PYTHONPATH=str(source))
    process = subprocess.Popen(
        [sys.executable, "-m", "adaptive_tracking", "serve", str(root), "--host", "127.0.0.1",
         "--port", "0", "--quiet"], stdout=subprocess.PIPE, stderr=log, text=True, env=env,
        cwd=str(source), preexec_fn=_reset_sigint, start_new_session=True)
    line = process.stdout.readline()
    marker = "http://127.0.0.1:"
    if marker not in line:
        stop_server(process)
        raise SystemExit(f"serve did not start: {line!r}")
    port = int(line.split(marker, 1)[1].split("/", 1)[0])
    return process, f"{marker}{port}/", port


def stop_server(process: subprocess.Popen) -> int | None:
    if process.poll() is None:
        try:
            os.killpg(process.pid, signal.SIGTERM)
            process.wait(timeout=5)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            process.wait(timeout=5)
    return process.returncode


def proc_status(pid: int) -> dict[str, int]:
    """VmRSS (kB) and Threads from /proc/PID/status (Linux); empty elsewhere."""
    found = {}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            key, _, value = line.partition(":")
            if key in ("VmRSS", "Threads"):
                found[key] = int(value.split()[0])
    except OSError:
        pass
    return found


class Sampler(threading.Thread):
    """Peak RSS and thread count of the server, every 0.2 s."""

    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.pid, self.peak_rss, self.peak_threads = pid, 0, 0
        self.running = True

    def run(self) -> None:
        while self.running:
            status = proc_status(self.pid)
            self.peak_rss = max(self.peak_rss, status.get("VmRSS", 0))
            self.peak_threads = max(self.peak_threads, status.get("Threads", 0))
            time.sleep(0.2)


# --------------------------------------------------------------------------- clients


class Stats:
    def __init__(self) -> None:
        self.latencies: list[float] = []
        self.errors: dict[str, int] = {}
        self.timeouts = 0
        self.bytes = 0

    def error(self, kind: str) -> None:
        self.errors[kind] = self.errors.get(kind, 0) + 1


async def _read_response(reader) -> tuple[int, bytes, bool]:
    """(status, body, server keeps the connection) of one response."""
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    headers = {}
    for line in lines[1:]:
        name, _, value = line.partition(":")
        headers[name.strip().lower()] = value.strip()
    body = await reader.readexactly(int(headers.get("content-length", 0)))
    return status, body, headers.get("connection", "").lower() != "close"


async def one_request(host: str, port: int, path: str, timeout: float, stats: Stats) -> None:
    """A request on a new connection (closed after the response)."""
    start = time.perf_counter()
    writer = None
    try:
        reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port), timeout)
        writer.write(f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nConnection: close\r\n\r\n"
                     .encode())
        status, body, _ = await asyncio.wait_for(_read_response(reader), timeout)
        if status != 200:
            stats.error(f"HTTP {status}")
        else:
            stats.latencies.append(time.perf_counter() - start)
            stats.bytes += len(body)
    except asyncio.TimeoutError:
        stats.timeouts += 1
    except (OSError, asyncio.IncompleteReadError, ValueError) as error:
        stats.error(type(error).__name__)
    finally:
        if writer is not None:
            writer.close()


async def keep_alive_client(host: str, port: int, paths: list[str], end: float, timeout: float,
                            stats: Stats, rng: random.Random) -> None:
    """Requests one after another on one connection (reopened if the server closes it)."""
    reader = writer = None
    while time.monotonic() < end:
        path = rng.choice(paths)
        start = time.perf_counter()
        try:
            if writer is None:
                reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port),
                                                        timeout)
            writer.write(f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n".encode())
            status, body, keep = await asyncio.wait_for(_read_response(reader), timeout)
            if status != 200:
                stats.error(f"HTTP {status}")
            else:
                stats.latencies.append(time.perf_counter() - start)
                stats.bytes += len(body)
            if not keep:
                writer.close()
                writer = None
        except asyncio.TimeoutError:
            stats.timeouts += 1
            if writer is not None:
                writer.close()
            writer = None
        except (OSError, asyncio.IncompleteReadError, ValueError) as error:
            stats.error(type(error).__name__)
            if writer is not None:
                writer.close()
            writer = None
    if writer is not None:
        writer.close()


class SlowLoad:
    """`count` connections sending one byte a second of a request that never ends, reopened
    when the server closes them, until `stop()`; counts the server's answers (408s)."""

    PREFIX = b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: "

    def __init__(self, host: str, port: int, count: int) -> None:
        self.host, self.port, self.count = host, port, count
        self.answers: dict[str, int] = {}
        self.reconnects = 0
        self._tasks: list[asyncio.Task] = []
        self._connected = 0

    async def _one(self) -> None:
        while True:
            try:
                reader, writer = await asyncio.open_connection(self.host, self.port)
            except OSError:
                await asyncio.sleep(1.0)
                continue
            self._connected += 1
            try:
                position = 0
                while True:
                    writer.write(self.PREFIX[position:position + 1] or b"a")
                    position += 1
                    try:
                        data = await asyncio.wait_for(reader.read(256), 1.0)
                    except asyncio.TimeoutError:
                        continue
                    if data.startswith(b"HTTP/1.1 "):
                        status = data.split(b" ", 2)[1].decode()
                        self.answers[status] = self.answers.get(status, 0) + 1
                    break  # answered or closed: reconnect
            except OSError:
                pass
            finally:
                self._connected -= 1
                writer.close()
            self.reconnects += 1

    async def start(self) -> None:
        self._tasks = [asyncio.create_task(self._one()) for _ in range(self.count)]
        deadline = time.monotonic() + 10.0
        while self._connected < self.count and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        await asyncio.sleep(2.1)  # two bytes each: every one is inside its request

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    def describe(self) -> str:
        answers = ", ".join(f"{n} x {s}" for s, n in sorted(self.answers.items())) or "none"
        return (f"{self.count} slow clients (one byte a second): server answers {answers}; "
                f"{self.reconnects} reconnects")


async def with_slow_clients(slow: int, host: str, port: int, work):
    """Run the coroutine `work()` while `slow` slow clients are connected; (its result, load)."""
    load = SlowLoad(host, port, slow) if slow else None
    if load:
        await load.start()
    try:
        return await work(), load
    finally:
        if load:
            await load.stop()


async def burst(host: str, port: int, paths: list[str], count: int, timeout: float) -> Stats:
    stats = Stats()
    await asyncio.gather(*(one_request(host, port, paths[k % len(paths)], timeout, stats)
                           for k in range(count)))
    return stats


async def soak(host: str, port: int, paths: list[str], clients: int, seconds: float,
               timeout: float, keep_alive: bool) -> Stats:
    stats = Stats()
    end = time.monotonic() + seconds

    async def fresh_connections(rng: random.Random) -> None:
        while time.monotonic() < end:
            await one_request(host, port, rng.choice(paths), timeout, stats)

    tasks = []
    for k in range(clients):
        rng = random.Random(k)
        tasks.append(keep_alive_client(host, port, paths, end, timeout, stats, rng)
                     if keep_alive else fresh_connections(rng))
    await asyncio.gather(*tasks)
    return stats


# --------------------------------------------------------------------------- report


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))
    return ordered[index]


def describe(stats: Stats) -> str:
    if not stats.latencies:
        return f"no request answered; errors {stats.errors}, timeouts {stats.timeouts}"
    ms = [1000 * v for v in stats.latencies]
    errors = sum(stats.errors.values())
    kinds = f" {stats.errors}" if stats.errors else ""
    return (f"{len(ms)} answered, {errors} errors{kinds}, {stats.timeouts} timeouts; "
            f"latency p50 {percentile(ms, 50):.1f} ms, p90 {percentile(ms, 90):.1f} ms, "
            f"p99 {percentile(ms, 99):.1f} ms, max {max(ms):.1f} ms "
            f"(mean {statistics.fmean(ms):.1f})")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="soak duration (default 60)")
    parser.add_argument("--clients", type=int, default=50, help="concurrent soak clients (50)")
    parser.add_argument("--burst", type=int, default=200,
                        help="simultaneous requests of the first burst (200; 0 skips it)")
    parser.add_argument("--timeout", type=float, default=30.0, help="per-request timeout (30 s)")
    parser.add_argument("--keep-alive", action="store_true",
                        help="soak clients keep their connection (default: one per request)")
    parser.add_argument("--slow-clients", type=int, default=0, metavar="N",
                        help="N connections sending one byte a second during the run (0)")
    parser.add_argument("--source", type=Path, default=REPO,
                        help="checkout whose adaptive_tracking to serve (default: this one)")
    args = parser.parse_args(argv)
    if not (0 < args.seconds <= 3600 and 0 < args.clients <= 1000 and 0 <= args.burst <= 2000
            and 0 <= args.slow_clients <= 900):
        parser.error("keep --seconds in (0, 3600], --clients in 1..1000, --burst in 0..2000, "
                     "--slow-clients in 0..900")

    workdir = Path(tempfile.mkdtemp(prefix="soak-serve-"))
    process = None
    try:
        paths = make_runs(workdir / "runs")
        log_path = workdir / "serve.log"
        with open(log_path, "w") as log:
            process, url, port = start_server(workdir / "runs", args.source.resolve(), log)
            time.sleep(0.3)  # let it settle before the first memory reading
            start = proc_status(process.pid)
            sampler = Sampler(process.pid)
            sampler.start()
            print(f"serving {url} from {args.source.resolve()} (pid {process.pid}); "
                  f"{len(paths)} paths; load average {os.getloadavg()[0]:.2f} at start")
            slow = args.slow_clients
            if args.burst:
                stats, load = asyncio.run(with_slow_clients(slow, "127.0.0.1", port, lambda: burst(
                    "127.0.0.1", port, paths, args.burst, args.timeout)))
                print(f"burst of {args.burst} simultaneous requests: {describe(stats)}")
                if load:
                    print(f"  with {load.describe()}")
            began = time.monotonic()
            stats, load = asyncio.run(with_slow_clients(slow, "127.0.0.1", port, lambda: soak(
                "127.0.0.1", port, paths, args.clients, args.seconds, args.timeout,
                args.keep_alive)))
            elapsed = time.monotonic() - began - (2.1 if slow else 0.0)
            end = proc_status(process.pid)
            sampler.running = False
            sampler.join()
            code = stop_server(process)
        text = log_path.read_text()
        print(f"soak: {args.clients} clients for {elapsed:.1f} s "
              f"({'kept-alive connections' if args.keep_alive else 'a connection per request'}): "
              f"{describe(stats)}; {len(stats.latencies) / elapsed:.0f} requests/s, "
              f"{stats.bytes / elapsed / 1e6:.1f} MB/s")
        if load:
            print(f"  with {load.describe()}")
        print(f"server memory (RSS): {start.get('VmRSS', 0) / 1024:.1f} MB at start, "
              f"{end.get('VmRSS', 0) / 1024:.1f} MB at end, {sampler.peak_rss / 1024:.1f} MB peak; "
              f"threads: {start.get('Threads', 0)} at start, {sampler.peak_threads} peak")
        print(f"server exit code on SIGTERM: {code}; its log: {len(text.splitlines())} line(s), "
              f"{text.count('Traceback')} traceback(s); "
              f"load average {os.getloadavg()[0]:.2f} at end")
        failed = stats.timeouts or sum(stats.errors.values()) or not stats.latencies
        return 1 if failed else 0
    finally:
        if process is not None:
            stop_server(process)
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
