"""A loopback CAN hub that speaks the socketcand protocol, so that processes on this machine
share a CAN bus.

Clients connect through a ``socketcand`` client (:mod:`hil.socketcand`, or python-can's
stock one).

Why: python-can's ``virtual`` bus lives inside one process. Across processes, the
candidates on this machine were ``udp_multicast`` (needs ``msgpack``, not installed
here, and it binds all interfaces and joins the group on the default route: not
loopback-only), ``socketcan`` on a ``vcan`` device (this kernel has no vcan module:
``ip link add vcan0 type vcan`` fails) and ``socketcand`` (TCP, stock python-can
client). This module is a minimal socketcand server that relays frames between its
clients instead of to a kernel CAN device: every ``< send ... >`` of one client goes
to every other client that opened the same channel as ``< frame ... >``.

Bounded: it listens on a loopback address only and serves only loopback peers, at most
``max_clients`` (8) at a time (one more is told ``< error ... >`` and closed); sockets are
non-blocking, each client's unsent output is capped at ``max_backlog_bytes`` (frames
beyond are dropped for that client and counted, so a client that does not read cannot
stall the others), and a line longer than 4 KiB is discarded.

Against a real bus, run the real socketcand daemon (github.com/linux-can/socketcand)
on the machine with the CAN interface and point the same ``socketcand`` configuration
at it; or use ``socketcan`` / ``pcan`` / ``kvaser`` / ``vector`` directly.

Protocol subset (socketcand rawmode): server ``< hi >``; client ``< open CH >``, server
``< ok >``; client ``< rawmode >``, server ``< ok >``; then client ``< send ID DLC
B0 B1 ... >`` (hex) and server ``< frame ID SECS.USECS DATAHEX >``. A client receives
frames only from ``join_delay_s`` after its ``rawmode`` (python-can reads the handshake
reply with a single ``recv`` and would choke on a frame glued to it).
"""

from __future__ import annotations

import argparse
import ipaddress
import selectors
import signal
import socket
import sys
import threading
import time

from mjcoop.errors import InputError, Range


def _check_loopback(host: str) -> None:
    try:
        addr = ipaddress.ip_address(socket.gethostbyname(host))
    except (OSError, ValueError) as exc:
        raise InputError(f"hub host: cannot resolve {host!r}: {exc}") from None
    if not addr.is_loopback:
        raise InputError(f"hub host: must be a loopback address (127.0.0.0/8), got {host!r}")


class _Client:
    __slots__ = ("buf", "channel", "dropped", "joined_at", "name", "out", "sock", "stage")

    def __init__(self, sock, name):
        self.sock = sock
        self.buf = b""
        self.out = bytearray()
        self.stage = "hi"
        self.channel = None
        self.joined_at = float("inf")
        self.name = name
        self.dropped = 0


class SocketcandHub:
    """``with SocketcandHub() as hub: ... hub.port ...`` (a thread serves it)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, join_delay_s: float = 0.05,
                 max_clients: int = 8, max_backlog_bytes: int = 1 << 20):
        _check_loopback(host)
        if isinstance(max_clients, bool) or not isinstance(max_clients, int) \
                or not 1 <= max_clients <= 1000:
            raise InputError(f"hub max_clients: must be an integer in [1, 1000], got "
                             f"{max_clients!r}")
        self.host = host
        self.join_delay_s = join_delay_s
        self.max_clients = max_clients
        self.max_backlog_bytes = int(max_backlog_bytes)
        self._srv = socket.create_server((host, port))
        self._srv.setblocking(False)
        self.port = self._srv.getsockname()[1]
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._srv, selectors.EVENT_READ, None)
        self._clients: dict[socket.socket, _Client] = {}
        self._stop = threading.Event()
        self._thread = None
        self.frames = 0
        self.errors = 0
        self.refused = 0
        self.dropped = 0

    # -- serving ----------------------------------------------------------------
    def serve(self, stop: threading.Event | None = None) -> None:
        stop = stop or self._stop
        while not stop.is_set():
            for key, ev in self._sel.select(timeout=0.1):
                if key.data is None:
                    self._accept()
                    continue
                if ev & selectors.EVENT_WRITE:
                    self._flush(key.data)
                if ev & selectors.EVENT_READ:
                    self._read(key.fileobj)
        self._close_all()

    def _accept(self) -> None:
        try:
            s, addr = self._srv.accept()
        except OSError:
            return
        try:
            loopback = ipaddress.ip_address(addr[0]).is_loopback
        except ValueError:
            loopback = False
        if not loopback or len(self._clients) >= self.max_clients:
            self.refused += 1
            why = "not a loopback client" if not loopback else "too many clients"
            try:
                s.setblocking(False)
                s.send(f"< error {why} >".encode("ascii"))
            except OSError:
                pass
            s.close()
            return
        s.setblocking(False)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        c = _Client(s, f"{addr[0]}:{addr[1]}")
        self._clients[s] = c
        self._sel.register(s, selectors.EVENT_READ, c)
        self._send(c, b"< hi >")

    def _drop(self, s) -> None:
        try:
            self._sel.unregister(s)
        except (KeyError, ValueError):
            pass
        self._clients.pop(s, None)
        try:
            s.close()
        except OSError:
            pass

    def _send(self, c: _Client, data: bytes) -> None:
        if c.out:
            if len(c.out) + len(data) > self.max_backlog_bytes:
                c.dropped += 1
                self.dropped += 1
                return
            c.out += data
            return
        try:
            n = c.sock.send(data)
        except BlockingIOError:
            n = 0
        except OSError:
            self.errors += 1
            self._drop(c.sock)
            return
        if n < len(data):
            c.out += data[n:]
            self._sel.modify(c.sock, selectors.EVENT_READ | selectors.EVENT_WRITE, c)

    def _flush(self, c: _Client) -> None:
        if c.sock not in self._clients:
            return
        try:
            n = c.sock.send(c.out)
        except BlockingIOError:
            return
        except OSError:
            self.errors += 1
            self._drop(c.sock)
            return
        del c.out[:n]
        if not c.out:
            self._sel.modify(c.sock, selectors.EVENT_READ, c)

    def _read(self, s) -> None:
        c = self._clients.get(s)
        if c is None:
            return
        try:
            data = s.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._drop(s)
            return
        buf = c.buf + data
        i = 0
        while True:
            a = buf.find(b"<", i)
            if a < 0:
                c.buf = b""
                return
            b = buf.find(b">", a)
            if b < 0:
                c.buf = buf[a:] if len(buf) - a < 4096 else b""
                return
            cmd = buf[a + 1:b].decode("ascii", "replace").split()
            i = b + 1
            self._command(c, cmd)
            if s not in self._clients:
                return

    def _command(self, c: _Client, cmd: list[str]) -> None:
        if not cmd:
            return
        op = cmd[0]
        if op == "open" and len(cmd) == 2:
            c.channel = cmd[1]
            c.stage = "open"
            self._send(c, b"< ok >")
        elif op == "rawmode":
            c.stage = "raw"
            c.joined_at = time.monotonic() + self.join_delay_s
            self._send(c, b"< ok >")
        elif op == "send" and c.stage == "raw" and len(cmd) >= 3:
            ident = cmd[1]
            try:
                int(ident, 16)
                dlc = int(cmd[2], 16)
                payload = bytes(int(x, 16) for x in cmd[3:3 + dlc])
            except ValueError:
                self.errors += 1
                return
            if len(ident) not in (3, 8) or not ident.isalnum() or not 0 <= dlc <= 64:
                self.errors += 1
                return
            now = time.time()
            line = f"< frame {ident} {now:.6f} {payload.hex().upper()} >".encode("ascii")
            t = time.monotonic()
            for other in list(self._clients.values()):
                if other is not c and other.stage == "raw" and other.channel == c.channel \
                        and other.joined_at <= t:
                    self._send(other, line)
            self.frames += 1
        elif op == "echo":
            self._send(c, b"< echo >")

    def _close_all(self) -> None:
        for s in list(self._clients):
            self._drop(s)
        try:
            self._sel.unregister(self._srv)
        except (KeyError, ValueError):
            pass
        self._srv.close()
        self._sel.close()

    # -- thread -----------------------------------------------------------------
    def start(self) -> SocketcandHub:
        self._thread = threading.Thread(target=self.serve, name="socketcand-hub", daemon=True)
        self._thread.start()
        return self

    def close(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    def bus_kwargs(self) -> dict:
        """What ``can.Bus(interface="socketcand", channel=..., **kw)`` needs."""
        return {"host": self.host, "port": self.port, "tcp_tune": True}


def main_hub(argv: list[str] | None = None) -> int:
    """``mjcoop hil hub [--host 127.0.0.1] [--port 29536]``: serve until SIGTERM/SIGINT."""
    ap = argparse.ArgumentParser(prog="mjcoop hil hub",
                                 description="loopback socketcand-protocol CAN hub")
    ap.add_argument("--host", default="127.0.0.1", help="loopback address to listen on")
    ap.add_argument("--port", type=int, default=29536, help="TCP port, 0 to 65535 (0: any free)")
    ap.add_argument("--max-clients", type=int, default=8,
                    help="clients served at a time (default 8)")
    args = ap.parse_args(argv)
    try:
        Range(0, 65535, integer=True).check("--port", args.port)
        Range(1, 64, integer=True).check("--max-clients", args.max_clients)
        hub = SocketcandHub(args.host, args.port, max_clients=args.max_clients)
    except (InputError, OSError) as exc:
        sys.stderr.write(f"mjcoop hil hub: error: {exc}\n")
        return 2
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    sys.stdout.write(f"hub ready {args.host} {hub.port}\n")
    sys.stdout.flush()
    hub.serve(stop)
    return 0


if __name__ == "__main__":
    raise SystemExit(main_hub())
