"""Raw ping-pong baselines: the fastest a plain Python program can exchange packets of the
same sizes on this machine, measured in the same run as the framework (docs/design.md,
"Performance").

``python -m bench.pingpong serve --transport udp|tcp [--busy-poll | --event-loop]`` is the
echo server; it prints ``listening PORT`` and answers every packet with one of
``--reply-bytes``. ``ping(...)`` is the client: a blocking (or busy-polling) loop for a given
duration. ``ping_event_loop(...)`` is the client on the event loop the host uses (uvloop,
``runtime.aio``), against the server's ``--event-loop``: a protocol callback that sends the
next request from the reply's ``datagram_received`` / ``data_received``, with nothing else in
it, the floor of any loop run by an event loop on both sides, as the asyncio host and the
emulator are.
``measure(..., placement=...)`` runs the client on the host's CPU and the echo server on the
box's, as the closed loop runs the host and the emulator (``bench.timing.Placement``).
"""

from __future__ import annotations

import argparse
import asyncio
import socket
import subprocess
import sys
import time
from dataclasses import dataclass

from bench.options import positive_int
from bench.placement import Placement, host_placed, pin
from protocol.errors import HapticError
from protocol.framing import FrameReassembler
from runtime.aio import run as run_async
from runtime.options import TRANSPORTS


@dataclass(frozen=True, slots=True)
class PingResult:
    transport: str
    busy_poll: bool
    rx_bytes: int
    tx_bytes: int
    round_trips: int
    elapsed_s: float

    @property
    def rate_hz(self) -> float:
        return self.round_trips / self.elapsed_s if self.elapsed_s > 0 else 0.0


def _serve(
    transport: str, busy_poll: bool, request_bytes: int, reply_bytes: int, event_loop: bool = False
) -> None:
    reply = bytes(reply_bytes)
    if event_loop:
        run_async(_serve_event_loop(transport, request_bytes, reply))
        return
    if transport == "udp":
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        print(f"listening {sock.getsockname()[1]}", flush=True)
        sock.setblocking(not busy_poll)
        recvfrom, sendto = sock.recvfrom, sock.sendto
        while True:
            try:
                data, addr = recvfrom(2048)
            except BlockingIOError:
                continue
            if data == b"quit":
                return
            sendto(reply, addr)
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    print(f"listening {server.getsockname()[1]}", flush=True)
    conn, _ = server.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    conn.setblocking(not busy_poll)
    frames = FrameReassembler(request_bytes)
    recv, send = conn.recv, conn.send
    while True:
        try:
            data = recv(65536)
        except BlockingIOError:
            continue
        if not data:
            return
        for _ in frames.feed(data):
            send(reply)


class EchoServer:
    """The echo server as a subprocess (so that the ping-pong crosses processes, like the
    closed loop), on CPU ``cpu`` if given."""

    def __init__(
        self,
        transport: str,
        busy_poll: bool,
        request_bytes: int,
        reply_bytes: int,
        cpu: int | None = None,
        event_loop: bool = False,
    ):
        self.transport = transport
        cmd = [
            sys.executable, "-m", "bench.pingpong", "serve",
            "--transport", transport,
            "--request-bytes", str(request_bytes),
            "--reply-bytes", str(reply_bytes),
        ]  # fmt: skip
        if busy_poll:
            cmd.append("--busy-poll")
        if event_loop:
            cmd.append("--event-loop")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        if cpu is not None:
            try:
                pin(self.proc.pid, cpu)  # one thread, pinned before it serves anything
            except HapticError:
                self.close()
                raise
        assert self.proc.stdout is not None  # stdout=PIPE
        line = self.proc.stdout.readline()
        if not line.startswith("listening "):
            self.close()
            raise HapticError(f"echo server did not start: {line!r}")
        self.port = int(line.split()[1])

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(5)

    def __enter__(self) -> EchoServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def ping(
    transport: str,
    port: int,
    rx_bytes: int,
    tx_bytes: int,
    duration_s: float,
    busy_poll: bool = False,
) -> PingResult:
    """Send ``tx_bytes``, wait for ``rx_bytes``, repeat for ``duration_s``."""
    request = bytes(tx_bytes)
    if transport == "udp":
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.connect(("127.0.0.1", port))
    else:
        sock = socket.create_connection(("127.0.0.1", port))
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.settimeout(1.0)
    send, recv = sock.send, sock.recv
    for _ in range(100):  # warm up
        send(request)
        _recv_exactly(recv, rx_bytes, transport)
    if busy_poll:
        sock.setblocking(False)
    n = 0
    clock = time.perf_counter
    t0 = clock()
    end = t0 + duration_s
    while True:
        send(request)
        if busy_poll:
            got = 0
            while got < rx_bytes:
                try:
                    got += len(recv(65536))
                except BlockingIOError:
                    pass
        else:
            _recv_exactly(recv, rx_bytes, transport)
        n += 1
        if not n & 0x3F and clock() >= end:
            break
    elapsed = clock() - t0
    if transport == "udp":
        sock.setblocking(True)
        sock.send(b"quit")
    sock.close()
    return PingResult(transport, busy_poll, rx_bytes, tx_bytes, n, elapsed)


class _EchoProtocol(asyncio.Protocol, asyncio.DatagramProtocol):
    """The event-loop echo: a reply for each request (UDP datagram, or TCP frame)."""

    def __init__(self, request_bytes: int, reply: bytes, done: asyncio.Future) -> None:
        self.reply = reply
        self.frames = FrameReassembler(request_bytes)
        self.done = done

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        if data == b"quit":
            self.done.set_result(None)
            return
        self.transport.sendto(self.reply, addr)

    def data_received(self, data: bytes) -> None:
        for _ in self.frames.feed(data):
            self.transport.write(self.reply)

    def connection_lost(self, exc) -> None:
        if not self.done.done() and isinstance(self.transport, asyncio.Transport):
            self.done.set_result(None)


async def _serve_event_loop(transport: str, request_bytes: int, reply: bytes) -> None:
    loop = asyncio.get_running_loop()
    done = loop.create_future()

    def protocol():
        return _EchoProtocol(request_bytes, reply, done)

    if transport == "udp":
        endpoint, _ = await loop.create_datagram_endpoint(protocol, local_addr=("127.0.0.1", 0))
        port = endpoint.get_extra_info("sockname")[1]
    else:
        server = await loop.create_server(protocol, "127.0.0.1", 0)
        sock = server.sockets[0]
        port = sock.getsockname()[1]
    print(f"listening {port}", flush=True)
    await done


class _PingProtocol(asyncio.Protocol, asyncio.DatagramProtocol):
    """The event-loop client: the next request is sent from the callback of each reply."""

    def __init__(self, transport: str, request: bytes, rx_bytes: int) -> None:
        self.kind = transport
        self.request = request
        self.frames = FrameReassembler(rx_bytes)
        self.replies = 0

    def connection_made(self, transport) -> None:
        self.transport = transport
        if self.kind == "udp":
            self.send = transport.sendto
            return
        self.send = transport.write
        transport.get_extra_info("socket").setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def datagram_received(self, data: bytes, addr) -> None:
        self.replies += 1
        self.send(self.request)

    def data_received(self, data: bytes) -> None:
        for _ in self.frames.feed(data):
            self.replies += 1
            self.send(self.request)


def ping_event_loop(
    transport: str, port: int, rx_bytes: int, tx_bytes: int, duration_s: float
) -> PingResult:
    """The ping-pong with both ends on an event loop: ``tx_bytes`` out from each reply's
    callback, for ``duration_s`` after a warm-up."""

    async def go() -> tuple[int, float]:
        loop = asyncio.get_running_loop()
        request = bytes(tx_bytes)

        def protocol():
            return _PingProtocol(transport, request, rx_bytes)

        conn: asyncio.BaseTransport
        if transport == "udp":
            conn, proto = await loop.create_datagram_endpoint(
                protocol, remote_addr=("127.0.0.1", port)
            )
        else:
            conn, proto = await loop.create_connection(protocol, "127.0.0.1", port)
        try:
            proto.send(request)
            await asyncio.sleep(0.1)  # warm up
            n0, t0 = proto.replies, time.perf_counter()
            await asyncio.sleep(duration_s)
            n, elapsed = proto.replies - n0, time.perf_counter() - t0
            if transport == "udp":
                proto.send(b"quit")
            return n, elapsed
        finally:
            conn.close()

    n, elapsed = run_async(go())
    return PingResult(transport, False, rx_bytes, tx_bytes, n, elapsed)


def _recv_exactly(recv, size: int, transport: str) -> None:
    if transport == "udp":
        recv(65536)
        return
    got = 0
    while got < size:
        chunk = recv(size - got)
        if not chunk:
            raise ConnectionError("echo server closed the connection")
        got += len(chunk)


def measure(
    transport: str,
    rx_bytes: int,
    tx_bytes: int,
    duration_s: float,
    busy_poll: bool = False,
    placement: Placement | None = None,
    event_loop: bool = False,
) -> PingResult:
    """Start an echo server subprocess and ping it; with ``placement``, the server runs on the
    box's CPU and this process (the client) on the host's; ``event_loop``: both ends on the
    event loop (``ping_event_loop``)."""
    box_cpu = None if placement is None else placement.box
    with (
        host_placed(placement),
        EchoServer(transport, busy_poll, tx_bytes, rx_bytes, box_cpu, event_loop) as server,
    ):
        if event_loop:
            return ping_event_loop(transport, server.port, rx_bytes, tx_bytes, duration_s)
        return ping(transport, server.port, rx_bytes, tx_bytes, duration_s, busy_poll)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.pingpong")
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("serve")
    s.add_argument("--transport", choices=TRANSPORTS, default="udp")
    s.add_argument("--busy-poll", action="store_true")
    s.add_argument("--event-loop", action="store_true")
    s.add_argument("--request-bytes", type=positive_int, default=16)
    s.add_argument("--reply-bytes", type=positive_int, default=8)
    args = p.parse_args(argv)
    try:
        _serve(
            args.transport, args.busy_poll, args.request_bytes, args.reply_bytes, args.event_loop
        )
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
