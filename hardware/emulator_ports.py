"""Board-side byte ports for the emulator: a pty (the host opens its slave path), a TCP listener
(the host opens ``socket://127.0.0.1:PORT``) or any pair of file descriptors.

Every port has ``url`` (what the host opens, or None), ``read(timeout) -> bytes`` (``b""`` when
nothing arrived), ``write(data)`` (bytes that cannot be delivered now are dropped and counted, as
a UART with nobody listening would) and ``close()``.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import tty

from perturb_robot.errors import HardwareError


class PortClosedError(HardwareError, OSError):
    """A read or write on a port that has been closed (an OSError too, as a closed serial port's
    is: the link treats both alike)."""


class FdPort:
    """Reads ``rfd``, writes ``wfd`` (non-blocking); ``url`` is None unless a subclass sets it."""

    url: str | None = None

    def __init__(self, rfd: int, wfd: int | None = None) -> None:
        self.rfd, self.wfd = rfd, rfd if wfd is None else wfd
        os.set_blocking(self.wfd, False)
        self.closed = False
        self.dropped = 0

    def read(self, timeout: float) -> bytes:
        if self.closed:
            raise PortClosedError(f"read on closed port {self.url}")
        ready, _, _ = select.select([self.rfd], [], [], timeout)
        if not ready:
            return b""
        try:
            return os.read(self.rfd, 4096)
        except BlockingIOError:
            return b""
        except OSError as err:  # EIO: a pty master whose slave side is gone
            if err.errno != errno.EIO:
                raise
            return b""

    def write(self, data: bytes) -> None:
        if self.closed:
            raise PortClosedError(f"write on closed port {self.url}")
        view = memoryview(data)
        while view:
            try:
                view = view[os.write(self.wfd, view) :]
            except OSError:  # full buffer (EAGAIN) or nobody at the other end (EIO)
                self.dropped += len(view)
                return

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            for fd in {self.rfd, self.wfd}:
                os.close(fd)


class PtyPort(FdPort):
    """A pty pair: the emulator holds the master and keeps the slave open (so a host closing and
    reopening the path never hangs the master up); ``url`` is the slave's path."""

    def __init__(self) -> None:
        master, self._slave = os.openpty()
        tty.setraw(self._slave)  # raw before anything is written: no echo, no newline mangling
        self.url = os.ttyname(self._slave)
        super().__init__(master)

    def close(self) -> None:
        if not self.closed:
            super().close()
            os.close(self._slave)


class TcpPort:
    """Listens on ``host:port`` (0 picks a free port) and serves one connection at a time; a new
    connection replaces the old one, as a reopened serial port would."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self._listener = socket.create_server((host, port))
        self._listener.setblocking(False)
        bound_host, bound_port = self._listener.getsockname()[:2]
        self.url = f"socket://{bound_host}:{bound_port}"
        self._conn: socket.socket | None = None
        self.closed = False
        self.dropped = 0

    def read(self, timeout: float) -> bytes:
        if self.closed:
            raise PortClosedError(f"read on closed port {self.url}")
        watch = [self._listener] + ([self._conn] if self._conn else [])
        ready, _, _ = select.select(watch, [], [], timeout)
        if self._listener in ready:
            conn, _ = self._listener.accept()
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._drop_conn()
            self._conn = conn
            return b""
        if self._conn is None or self._conn not in ready:
            return b""
        try:
            data = self._conn.recv(4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:  # the host closed its end
            self._drop_conn()
        return data

    def write(self, data: bytes) -> None:
        if self.closed:
            raise PortClosedError(f"write on closed port {self.url}")
        if self._conn is None:
            self.dropped += len(data)
            return
        try:
            sent = self._conn.send(data)
        except OSError:
            sent = 0
        self.dropped += len(data) - sent

    def _drop_conn(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._drop_conn()
            self._listener.close()
