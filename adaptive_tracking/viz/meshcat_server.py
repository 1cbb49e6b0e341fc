"""meshcat's ZMQ/websocket server, bound to loopback only, for the live view.

meshcat 0.3.2's `python -m meshcat.servers.zmqserver` binds its ZMQ socket to 127.0.0.1 but
its tornado HTTP server to every interface (`app.listen(port)` with no address). This module
runs the same server with `tornado.web.Application.listen` pinned to 127.0.0.1, and exits on
its own when the process that started it is gone (a SIGKILLed parent cannot clean up).

Run as `python -m adaptive_tracking.viz.meshcat_server [--parent-pid PID] [meshcat args...]`;
it prints meshcat's `zmq_url=...` and `web_url=...` lines on stdout.
"""

from __future__ import annotations

import os
import sys
import threading
import time

LOOPBACK = "127.0.0.1"


def _exit_with_parent(parent_pid: int) -> None:
    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def main(argv: list[str] | None = None) -> None:
    import tornado.web
    from meshcat.servers import zmqserver

    args = list(sys.argv[1:] if argv is None else argv)
    if "--parent-pid" in args:
        where = args.index("--parent-pid")
        _exit_with_parent(int(args[where + 1]))
        del args[where:where + 2]

    listen = tornado.web.Application.listen

    def listen_on_loopback(self, port, address=None, **kwargs):
        return listen(self, port, address=LOOPBACK, **kwargs)

    tornado.web.Application.listen = listen_on_loopback
    sys.argv = [sys.argv[0]] + args
    zmqserver.main()


if __name__ == "__main__":
    main()
