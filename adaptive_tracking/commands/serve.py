"""`adaptive-tracking serve DIR [--host 127.0.0.1] [--port 8000]`: browse the runs under DIR
(index of runs with key metrics, replays, figures, metrics files) over HTTP on loopback."""

from __future__ import annotations

import argparse
import signal
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", metavar="DIR",
                        help="folder holding runs (any sub-folder with a metrics.json)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=8000,
                        help="TCP port (default 8000; 0 picks a free one)")
    parser.add_argument("--quiet", action="store_true", help="do not log each request")


def run(args: argparse.Namespace) -> int:
    from adaptive_tracking.server import find_runs, make_server

    server = make_server(args.directory, host=args.host, port=args.port, quiet=args.quiet)

    def on_sigterm(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        count = len(find_runs(server.root))
        print(f"serving {count} run(s) under {server.root} at {server.url} (Ctrl-C to stop)",
              flush=True)
        if args.host not in ("127.0.0.1", "localhost", "::1"):
            print(f"warning: listening on {args.host}: other machines can read these files",
                  file=sys.stderr, flush=True)
        server.serve_forever()
    except KeyboardInterrupt:
        print("adaptive-tracking serve: stopped", file=sys.stderr, flush=True)
    finally:
        signal.signal(signal.SIGTERM, previous)
        server.server_close()
    return 0
