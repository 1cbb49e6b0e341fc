"""`adaptive-tracking serve DIR [--host 127.0.0.1] [--port 8000]`: browse the runs and studies
under DIR (index of studies and of runs with key metrics; a study's report and plots; replays,
figures, metrics files) over HTTP on loopback.

No client can block another: an event loop holds the connections, a request not complete 10 s
after it began gets 408, over-long request lines 414, oversized headers 431 (the limits are in
docs/guide/serve.md).

SIGINT (Ctrl-C) and SIGTERM stop it within a second: the handler only asks the server loop to
return, then every connection and worker is closed; it says so in one line and exits 130 or
143 (128 + the signal number, as a shell reports a process killed by it)."""

from __future__ import annotations

import argparse
import signal
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", metavar="DIR",
                        help="folder holding runs (any sub-folder with a metrics.json) and studies "
                             "(a sub-folder with a results.parquet or study.json)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=8000,
                        help="TCP port (default 8000; 0 picks a free one)")
    parser.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                        help="also answer requests whose Host header is NAME (repeatable); "
                             "by default only localhost, 127.0.0.1, [::1] and --host are "
                             "answered, against DNS rebinding")
    parser.add_argument("--quiet", action="store_true", help="do not log each request")


def run(args: argparse.Namespace) -> int:
    from adaptive_tracking.viz.server import find_runs, make_server
    from adaptive_tracking.viz.study_page import find_studies

    server = make_server(args.directory, host=args.host, port=args.port, quiet=args.quiet,
                         allowed_hosts=args.allow_host)
    received: list[int] = []

    def on_signal(signum, frame):
        # Only set a flag and wake the loop: raising here (KeyboardInterrupt) could land in the
        # middle of the loop's bookkeeping.
        received.append(signum)
        server.request_stop()

    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        # A SIGINT ignored at start (a background job of a non-interactive shell, nohup) stays
        # ignored, as the shell asked.
        if signum == signal.SIGINT and signal.getsignal(signum) == signal.SIG_IGN:
            continue
        previous[signum] = signal.signal(signum, on_signal)
    try:
        count = len(find_runs(server.root))
        studies = len(find_studies(server.root))
        print(f"serving {count} run(s)" + (f" and {studies} study(ies)" if studies else "")
              + f" under {server.root} at {server.url} (Ctrl-C to stop)", flush=True)
        if args.host not in ("127.0.0.1", "localhost", "::1"):
            print(f"warning: listening on {args.host}: other machines can read these files",
                  file=sys.stderr, flush=True)
        if server.listen_backlog < 256:
            print(f"warning: the kernel caps the listen queue at {server.listen_backlog} "
                  "(net.core.somaxconn); larger bursts of clients will wait",
                  file=sys.stderr, flush=True)
        if not received:
            server.serve_forever()
    finally:
        server.server_close()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if not received:
        return 0
    name = signal.Signals(received[0]).name
    print(f"adaptive-tracking serve: stopped on {name} after {server.requests_served} "
          "request(s); all connections closed", file=sys.stderr, flush=True)
    return 128 + received[0]
