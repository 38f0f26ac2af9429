"""A TCP relay that delays every byte by a fixed time in each direction: a stand-in for netem.

Each accepted connection is forwarded to the target; each direction has a reader thread that
timestamps the chunks it reads and a writer thread that sends each chunk once its delay is up,
so the order is kept and the added one-way delay is `delay_s` (plus scheduling jitter).
"""

from __future__ import annotations

import contextlib
import queue
import socket
import threading
import time


class DelayingRelay:
    def __init__(self, target: tuple[str, int], delay_s: float, listen_host: str = "127.0.0.1") -> None:
        self.target = target
        self.delay_s = delay_s
        self._server = socket.create_server((listen_host, 0))
        self.port: int = self._server.getsockname()[1]
        self._closed = threading.Event()
        self._sockets: list[socket.socket] = []
        threading.Thread(target=self._accept, name="relay-accept", daemon=True).start()

    def _accept(self) -> None:
        while not self._closed.is_set():
            try:
                client, _ = self._server.accept()
            except OSError:
                return  # closed
            try:
                upstream = socket.create_connection(self.target)
            except OSError:
                client.close()  # target not listening yet: the client retries, as with no relay
                continue
            for sock in (client, upstream):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._sockets.append(sock)
            self._pipe(client, upstream)
            self._pipe(upstream, client)

    def _pipe(self, source: socket.socket, destination: socket.socket) -> None:
        chunks: queue.SimpleQueue[tuple[float, bytes]] = queue.SimpleQueue()

        def read() -> None:
            while True:
                try:
                    data = source.recv(65536)
                except OSError:
                    data = b""
                chunks.put((time.monotonic() + self.delay_s, data))
                if not data:
                    return

        def write() -> None:
            while True:
                due_s, data = chunks.get()
                time.sleep(max(0.0, due_s - time.monotonic()))
                if not data:
                    destination.close()
                    return
                try:
                    destination.sendall(data)
                except OSError:
                    return

        threading.Thread(target=read, name="relay-read", daemon=True).start()
        threading.Thread(target=write, name="relay-write", daemon=True).start()

    def close(self) -> None:
        self._closed.set()
        self._server.close()
        for sock in self._sockets:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()
