"""The run browser's connection layer: one asyncio event loop owns every socket, so that no
number of slow, idle or silent clients delays anyone else (issue 20).

`LoopServer` binds a listening socket at once (a burst of clients waits in the kernel's listen
queue even before serving starts) and, in `serve_forever`, runs an event loop that

- accepts connections and keeps each one in a coroutine, which costs no thread however long
  the client takes;
- reads each request's head (request line and headers) itself, within limits: a request line
  longer than `MAX_REQUEST_LINE` bytes gets 414, a header section longer than
  `MAX_HEADER_BYTES` gets 431, and a head not complete `request_timeout` s after its first
  byte arrived (the whole-request deadline, however steadily the bytes trickle in) gets 408;
  every one of these is answered and the connection closed;
- hands each complete head to a bounded pool of `workers` threads, which compute the response
  (files, pages) without touching a socket (`handle_request`, a subclass's), and writes the
  response back; a response that cannot be written within `request_timeout` s per flush
  (a client that stops reading) is dropped;
- closes a connection that sits idle between requests (or says nothing after connecting) for
  `idle_timeout` s, silently;
- holds at most `max_connections` connections: when a new client arrives at that limit, the
  connection idle (or stuck in its head) the longest is closed to make room, so a crowd of
  slow clients cannot lock out a new one.

Every log line goes through `LoopServer.log`, which escapes control characters and cuts the
line to `MAX_LOG_LINE` characters (a 60,000-character URL is not a 60,000-character log line).

`request_stop()` only sets a flag and writes a byte to a socket pair, so it is safe in a signal
handler; `serve_forever` then closes every connection and returns, and `server_close` stops the
pool. The limits are described for users in docs/guide/serve.md.

This module is long because reading request heads within deadlines and limits, writing
responses within stall deadlines, eviction and a clean stop are one state machine per
connection; split across modules, each part would have to know the others' states.
"""

from __future__ import annotations

import asyncio
import email.utils
import errno
import socket
import sys
import threading
import traceback
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from http import HTTPStatus
from pathlib import Path

from adaptive_tracking.exceptions import ServeError

MAX_REQUEST_LINE = 8190  # bytes, as Apache's LimitRequestLine; longer: 414
MAX_HEADER_BYTES = 32 * 1024  # the header section after the request line; longer: 431
MAX_LOG_LINE = 400  # characters of one log line, the rest cut with a note of how much
READ_SIZE = 64 * 1024
SENDFILE_CHUNK = 4 << 20  # a large file goes out in pieces, each under the stall deadline
LINGER_S, LINGER_BYTES = 2.0, 1 << 20  # what a closing connection still reads and drops

_IDLE, _HEAD, _BUSY = "idle", "head", "busy"
_ABORT, _CLOSE, _LINGER = "abort", "close", "linger"
HANGUP_ERRORS = (ConnectionError, asyncio.IncompleteReadError)


@dataclass
class Response:
    """What a worker computed for one request: the bytes to send (status line, headers and,
    for small bodies, the body), optionally an open file whose first `file_size` bytes follow
    (sent by the kernel, `sendfile`), whether to close the connection afterwards, and the
    request line (for log lines)."""

    data: bytes
    close: bool
    request_line: str = ""
    file: object | None = None
    file_size: int = 0

    def release(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None


class _Refusal(Exception):
    """A request the loop answers itself, before any worker sees it (414, 431)."""

    def __init__(self, status: int, reason: str) -> None:
        super().__init__(reason)
        self.status, self.reason = status, reason


class _Connection:
    """One accepted connection: its writer (to close it), its task, and what it is doing
    (`_IDLE` between requests, `_HEAD` while its request head arrives, `_BUSY` while it is
    served) since when (loop time): what eviction at `max_connections` looks at."""

    __slots__ = ("address", "since", "state", "task", "writer")

    def __init__(self, address) -> None:
        self.address = address
        self.state, self.since = _IDLE, 0.0
        self.writer = self.task = None


def printable(text: str) -> str:
    """`text` with control characters escaped (a log line stays one line)."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def bounded(line: str, limit: int = MAX_LOG_LINE) -> str:
    """`line` (escaped) cut to `limit` characters, saying how many were cut."""
    line = printable(line)
    if len(line) <= limit:
        return line
    keep = limit - 40  # the note below is at most 32 characters for any line under 10**10
    return f"{line[:keep]}... [{len(line) - keep} more characters]"


def _head_end(buffer: bytearray, line_end: int) -> int:
    """Index just past the blank line ending the head whose request line ends at `line_end`
    (the index of its LF), or 0 if the head is not complete yet. CRLF and bare LF both end
    lines, as the standard library's parser accepts."""
    ends = [k + n for k, n in ((buffer.find(b"\n\r\n", line_end), 3),
                              (buffer.find(b"\n\n", line_end), 2)) if k >= 0]
    return min(ends) if ends else 0


def _first_line(buffer: bytes | bytearray, limit: int = 120) -> str:
    return bytes(buffer[:limit]).split(b"\n", 1)[0].rstrip(b"\r").decode("latin-1")


class LoopServer:
    """Listen on (host, port) at once; `serve_forever` serves until `request_stop`/`shutdown`.
    Subclasses answer requests in `handle_request`; see the module docstring for the design and
    the limits. `url`, `server_address`, `open_connections` and `requests_served` describe it."""

    request_queue_size = 512  # the listen backlog asked for (the kernel may cap it)

    def __init__(self, host: str, port: int, quiet: bool = False, *, workers: int = 16,
                 idle_timeout: float = 10.0, request_timeout: float = 10.0,
                 max_connections: int = 1024) -> None:
        if workers < 1 or idle_timeout <= 0 or request_timeout <= 0 or max_connections < 1:
            raise ServeError("workers, timeouts and max_connections must be positive")
        self.quiet = quiet
        self.workers = int(workers)
        self.idle_timeout = float(idle_timeout)
        self.request_timeout = float(request_timeout)
        self.max_connections = int(max_connections)
        self.thread_name_prefix = f"serve-worker-{id(self):x}"
        self.stopping = False  # a plain flag: request_stop may run in a signal handler
        self.requests_served = 0
        self._count_lock = threading.Lock()
        self._connections: dict[_Connection, None] = {}  # the loop thread's only
        self._room: asyncio.Event | None = None
        self._stopped: asyncio.Future | None = None
        self._loop_running = False
        self._loop_thread: threading.Thread | None = None
        self._loop_done = threading.Event()
        self._loop_done.set()
        self._pool = ThreadPoolExecutor(max_workers=self.workers,
                                        thread_name_prefix=self.thread_name_prefix)
        self._wake_receive, self._wake_send = socket.socketpair()
        for end in (self._wake_receive, self._wake_send):
            end.setblocking(False)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        try:
            self.socket = socket.create_server((host, port), family=family,
                                               backlog=self.request_queue_size)
        except BaseException:
            self._release()
            raise
        self.socket.setblocking(False)
        self.server_address = self.socket.getsockname()

    # ---- what subclasses provide

    def handle_request(self, head: bytes, address) -> Response:
        """The response to one complete request head (runs in a worker thread)."""
        raise NotImplementedError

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
        return len(self._connections)

    def count_request(self) -> None:
        with self._count_lock:
            self.requests_served += 1

    def log(self, line: str) -> None:
        """Write one log line to stderr (unless quiet), escaped and cut to MAX_LOG_LINE."""
        if not self.quiet:
            sys.stderr.write(bounded(line) + "\n")

    def request_stop(self) -> None:
        """Ask `serve_forever` to return; returns at once (safe in a signal handler or in the
        loop thread itself, unlike `shutdown`)."""
        self.stopping = True
        try:
            self._wake_send.send(b"\0")
        except OSError:  # buffer full (already woken) or closed (stopped)
            pass

    def shutdown(self) -> None:
        """Stop `serve_forever` (running in another thread) and wait until it has returned."""
        self.request_stop()
        if self._loop_running:
            self._loop_done.wait()

    def serve_forever(self, poll_interval: float = 0.5) -> None:
        """Serve until `request_stop`; every connection is closed when it returns.
        (`poll_interval` is accepted for socketserver's signature; nothing polls.)"""
        self._loop_running = True
        self._loop_thread = threading.current_thread()
        self._loop_done.clear()
        try:
            if self.stopping:
                return
            loop = asyncio.new_event_loop()  # not asyncio.run: it would take over SIGINT
            try:
                loop.run_until_complete(self._main())
            finally:
                loop.run_until_complete(loop.shutdown_asyncgens())
                loop.close()
        finally:
            self._loop_running = False
            self._loop_done.set()

    def server_close(self) -> None:
        """Close the listening socket and every connection and stop the workers (a worker
        finishes the response it computes: that touches files only, never a socket)."""
        self.request_stop()
        if self._loop_running and threading.current_thread() is not self._loop_thread:
            self._loop_done.wait(10.0)  # the loop closes the connections as it returns
        try:
            self.socket.close()
        except OSError:
            pass
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._release()

    # ---- the loop

    def _release(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        for end in (self._wake_receive, self._wake_send):
            end.close()

    def _on_wake(self) -> None:
        try:
            while self._wake_receive.recv(4096):
                pass
        except OSError:
            pass
        if self.stopping and not self._stopped.done():
            self._stopped.set_result(None)

    async def _main(self) -> None:
        loop = asyncio.get_running_loop()
        self._stopped = loop.create_future()
        self._room = asyncio.Event()
        loop.add_reader(self._wake_receive, self._on_wake)
        accepting = loop.create_task(self._accept_forever())
        try:
            if not self.stopping:
                await self._stopped
        finally:
            loop.remove_reader(self._wake_receive)
            accepting.cancel()
            tasks = [accepting]
            for connection in list(self._connections):
                if connection.writer is not None:
                    connection.writer.transport.abort()
                if connection.task is not None:
                    connection.task.cancel()
                    tasks.append(connection.task)
            await asyncio.gather(*tasks, return_exceptions=True)
            self._connections.clear()

    async def _accept_forever(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            if len(self._connections) >= self.max_connections:
                await self._readable(self.socket)  # someone is waiting to connect
                if not self._evict():
                    self._room.clear()  # every connection is being served: wait for one
                    if len(self._connections) >= self.max_connections:
                        await self._room.wait()
                    continue
            try:
                sock, address = await loop.sock_accept(self.socket)
            except OSError as error:
                if error.errno in (errno.EMFILE, errno.ENFILE) and self._evict():
                    continue
                self.log(f"accept failed: {error}")
                await asyncio.sleep(0.1)  # e.g. out of descriptors: keep serving who we have
                continue
            connection = _Connection(address)
            self._connections[connection] = None
            connection.task = loop.create_task(self._serve(connection, sock))

    async def _readable(self, sock: socket.socket) -> None:
        loop = asyncio.get_running_loop()
        ready = loop.create_future()
        loop.add_reader(sock, lambda: ready.done() or ready.set_result(None))
        try:
            await ready
        finally:
            loop.remove_reader(sock)

    def _evict(self) -> bool:
        """Close the connection idle longest, else the one whose head has been arriving
        longest; False if every connection is being served."""
        for state in (_IDLE, _HEAD):
            waiting = [c for c in self._connections if c.state == state and c.writer]
            if waiting:
                oldest = min(waiting, key=lambda c: c.since)
                if state == _HEAD:
                    self.log(f"{oldest.address[0]} - dropped an incomplete request to make room "
                             f"for a new client (max_connections {self.max_connections})")
                self._connections.pop(oldest, None)
                oldest.writer.transport.abort()
                oldest.task.cancel()
                return True
        return False

    async def _serve(self, connection: _Connection, sock: socket.socket) -> None:
        loop = asyncio.get_running_loop()
        reader = writer = None
        buffer = bytearray()  # bytes received and not yet part of an answered request
        request_line = ""
        ending = _ABORT  # how the connection is closed: see _close
        try:
            reader, writer = await asyncio.open_connection(sock=sock, limit=READ_SIZE)
            connection.writer = writer
            while not self.stopping:
                request_line = ""
                self._set_state(connection, _IDLE)
                if not await self._await_request(reader, buffer):
                    ending = _CLOSE  # idle timeout, or the client closed between requests
                    return
                self._set_state(connection, _HEAD)
                request_line = _first_line(buffer)
                try:
                    async with asyncio.timeout(self.request_timeout):
                        head = await self._read_head(reader, buffer)
                except TimeoutError:
                    self.count_request()
                    self.log(f"{connection.address[0]} - 408 Request Timeout: client stalled; "
                             f"its request was not complete {self.request_timeout:g} s after "
                             f"it began (request line begins {_first_line(buffer)!r})")
                    await self._send_refusal(writer, 408, "the request was not complete "
                                             f"within {self.request_timeout:g} s")
                    ending = _LINGER  # the rest of the request may still be on its way
                    return
                except _Refusal as refusal:
                    self.count_request()
                    self.log(f"{connection.address[0]} - {refusal.status} "
                             f"{HTTPStatus(refusal.status).phrase}: {refusal.reason} "
                             f"(request line begins {_first_line(buffer)!r})")
                    await self._send_refusal(writer, refusal.status, refusal.reason)
                    ending = _LINGER
                    return
                self._set_state(connection, _BUSY)
                response = await loop.run_in_executor(self._pool, self._answer, head,
                                                      connection.address)
                request_line = response.request_line or request_line
                try:
                    await self._send(writer, response)
                finally:
                    response.release()
                if response.close:
                    ending = _LINGER if buffer else _CLOSE  # unread input (a body?) or not
                    return
        except HANGUP_ERRORS as error:
            if not self.stopping:
                doing = f"during {request_line!r}" if request_line else "between requests"
                self.log(f"{connection.address[0]} - client hung up {doing} "
                         f"({type(error).__name__})")
        except TimeoutError:
            if not self.stopping:
                self.log(f"{connection.address[0]} - client stopped reading the response to "
                         f"{request_line!r}; dropped after {self.request_timeout:g} s")
        except asyncio.CancelledError:
            pass  # stopping, or evicted to make room
        except OSError as error:
            if not self.stopping:
                self.log(f"{connection.address[0]} - connection error: {error}")
        finally:
            self._connections.pop(connection, None)
            self._room.set()
            if writer is None:
                sock.close()
            else:
                await self._close(writer, reader, _ABORT if self.stopping else ending)

    def _set_state(self, connection: _Connection, state: str) -> None:
        connection.state, connection.since = state, asyncio.get_running_loop().time()
        if state != _BUSY:
            self._room.set()  # evictable now: a client waiting at max_connections may enter

    async def _await_request(self, reader: asyncio.StreamReader, buffer: bytearray) -> bool:
        """Wait up to idle_timeout for the first byte of a request (empty lines before it are
        skipped, RFC 9112 2.2, but do not extend the wait); False if none comes."""
        try:
            async with asyncio.timeout(self.idle_timeout):
                while True:
                    while buffer[:1] in (b"\r", b"\n"):
                        del buffer[:1]
                    if buffer:
                        return True
                    chunk = await reader.read(READ_SIZE)
                    if not chunk:
                        return False
                    buffer += chunk
        except TimeoutError:
            return False

    async def _read_head(self, reader: asyncio.StreamReader, buffer: bytearray) -> bytes:
        """The request head (through its blank line), taken out of `buffer`, reading more as
        needed; what follows it (a pipelined request) stays in `buffer`."""
        scanned = 0
        while True:
            line_end = buffer.find(b"\n", scanned)
            if line_end < 0:
                if len(buffer) > MAX_REQUEST_LINE:
                    raise _Refusal(414, f"the request line is longer than {MAX_REQUEST_LINE} "
                                        "bytes")
                scanned = len(buffer)
            elif line_end > MAX_REQUEST_LINE:
                raise _Refusal(414, f"the request line is longer than {MAX_REQUEST_LINE} bytes")
            else:
                end = _head_end(buffer, line_end)
                if end:
                    if end - line_end > MAX_HEADER_BYTES:
                        raise _Refusal(431, "the header section is longer than "
                                            f"{MAX_HEADER_BYTES} bytes")
                    head = bytes(buffer[:end])
                    del buffer[:end]
                    return head
                if len(buffer) - line_end > MAX_HEADER_BYTES:
                    raise _Refusal(431, f"the header section is longer than {MAX_HEADER_BYTES} "
                                        "bytes")
                scanned = line_end  # the blank line may straddle what arrives next
            chunk = await reader.read(READ_SIZE)
            if not chunk:
                raise asyncio.IncompleteReadError(bytes(buffer), None)
            buffer += chunk

    def _answer(self, head: bytes, address) -> Response:
        """handle_request in a worker; a bug of ours is a 500 and a logged traceback."""
        try:
            return self.handle_request(head, address)
        except Exception:  # noqa: BLE001 - log it, answer, keep serving
            self.log(f"{address[0]} - internal error on {_first_line(head)!r}:")
            for line in traceback.format_exc().rstrip().splitlines():
                self.log("    " + line)
            self.count_request()
            return Response(_plain_response(500, "internal error (logged by the server)"),
                            close=True, request_line=_first_line(head))

    async def _send(self, writer: asyncio.StreamWriter, response: Response) -> None:
        """Write the response; each flush must finish within request_timeout."""
        writer.write(response.data)
        async with asyncio.timeout(self.request_timeout):
            await writer.drain()
        if response.file is None:
            return
        loop = asyncio.get_running_loop()
        offset = 0
        while offset < response.file_size:
            count = min(SENDFILE_CHUNK, response.file_size - offset)
            async with asyncio.timeout(self.request_timeout):
                sent = await loop.sendfile(writer.transport, response.file, offset, count)
            if not sent:  # the file shrank since its size was announced: out of step
                response.close = True
                return
            offset += sent

    async def _send_refusal(self, writer: asyncio.StreamWriter, status: int, reason: str) -> None:
        writer.write(_plain_response(status, reason))
        async with asyncio.timeout(self.request_timeout):
            await writer.drain()

    async def _close(self, writer: asyncio.StreamWriter, reader: asyncio.StreamReader,
                     ending: str) -> None:
        """Close the connection: `_ABORT` at once (stopping, errors, eviction); `_CLOSE` after
        the last bytes went out; `_LINGER` (after a refusal, or with unread input) half-closes,
        then reads and drops what the client still sends (up to LINGER_BYTES, for LINGER_S s)
        before closing, so that closing with unread input (the rest of a 70,000-byte URL) does
        not reset the connection and destroy the answer in flight. A client that does not take
        the last bytes within request_timeout is cut off."""
        transport = writer.transport
        if ending == _ABORT or transport.is_closing():
            transport.abort()
            return
        try:
            if ending == _LINGER:
                async with asyncio.timeout(self.request_timeout):
                    await writer.drain()
                if writer.can_write_eof():
                    writer.write_eof()
                dropped = 0
                async with asyncio.timeout(LINGER_S):
                    while dropped < LINGER_BYTES:
                        chunk = await reader.read(READ_SIZE)
                        if not chunk:
                            break
                        dropped += len(chunk)
            writer.close()
            async with asyncio.timeout(self.request_timeout):
                await writer.wait_closed()
        except (TimeoutError, OSError, asyncio.CancelledError):
            transport.abort()


def _plain_response(status: int, reason: str) -> bytes:
    """A complete `status` response that closes the connection, with a one-line text body."""
    body = f"{status} {HTTPStatus(status).phrase}: {reason}\n".encode()
    return (f"HTTP/1.1 {status} {HTTPStatus(status).phrase}\r\n"
            "Server: adaptive-tracking-serve\r\n"
            f"Date: {email.utils.formatdate(usegmt=True)}\r\n"
            "Content-Type: text/plain; charset=utf-8\r\n"
            f"Content-Length: {len(body)}\r\n"
            "X-Content-Type-Options: nosniff\r\n"
            "Connection: close\r\n\r\n").encode() + body
