"""The fleet's transport: ZeroMQ sockets behind a small seam. benchmarks/bench_transport.py
compares pyzmq with eclipse-zenoh on this machine (docs/fleet.md has the figures): pyzmq was
the faster at p50 and p99, the lighter, and the simpler to keep on loopback.

Two planes:
- the data plane carries the links' frames (fleet/_wire.py): every robot binds one `Inbox`
  (a PULL socket) and pushes to the inbox of each of its followers through an `Outbox` (a PUSH
  socket per destination). An attacker on a link binds an inbox of its own and is given as the
  destination of the links it sits on: every frame of those links passes through it, as
  through a man in the middle on a switched network.
- the control plane carries the orchestrator's commands and the robots' answers, as msgpack
  maps: a ROUTER socket at the orchestrator, a DEALER per robot named by its id. It is the
  simulator's own plumbing (clock, world, records), not a link under attack.

Every socket has LINGER 0 (a process that ends does not wait for unsent frames) and a bound
queue (high-water mark): a flood fills a queue, it does not fill the memory.
"""

from __future__ import annotations

from typing import Any

import msgpack
import zmq

QUEUE = 100_000  # frames a socket queues at most (its high-water mark)


def _tune(sock: zmq.Socket) -> zmq.Socket:
    sock.setsockopt(zmq.LINGER, 0)
    sock.setsockopt(zmq.SNDHWM, QUEUE)
    sock.setsockopt(zmq.RCVHWM, QUEUE)
    return sock


def encode(obj: dict[str, Any]) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def decode(data: bytes) -> dict[str, Any]:
    out = msgpack.unpackb(data, raw=False, strict_map_key=False)
    if not isinstance(out, dict):
        raise ValueError("a control message is a map")
    return out


class Inbox:
    """A robot's (or an attacker's) data-plane socket, bound on `host` (port 0: a free one)."""

    def __init__(self, ctx: zmq.Context, host: str, port: int = 0) -> None:
        self.sock = _tune(ctx.socket(zmq.PULL))
        if port:
            self.sock.bind(f"tcp://{host}:{port}")
        else:
            self.sock.bind_to_random_port(f"tcp://{host}")
        self.endpoint: str = self.sock.getsockopt_string(zmq.LAST_ENDPOINT)

    def receive(self, timeout: float) -> bytes | None:
        """The next frame, or None after `timeout` seconds."""
        if self.sock.poll(int(timeout * 1000)):
            return self.sock.recv(copy=True)
        return None

    def wait(self, timeout: float) -> bool:
        """Whether a frame is here within `timeout` seconds (it is left here)."""
        return bool(self.sock.poll(max(0, int(timeout * 1000))))

    def drain(self) -> list[bytes]:
        """Every frame already here (no wait)."""
        out = []
        while True:
            try:
                out.append(self.sock.recv(zmq.NOBLOCK, copy=True))
            except zmq.Again:
                return out


class Outbox:
    """A push socket to one destination's inbox."""

    def __init__(self, ctx: zmq.Context, endpoint: str) -> None:
        self.sock = _tune(ctx.socket(zmq.PUSH))
        self.sock.connect(endpoint)
        self.endpoint = endpoint

    def send(self, frame: bytes) -> bool:
        """Queue a frame; False if the queue is full (the frame is dropped)."""
        try:
            self.sock.send(frame, zmq.NOBLOCK, copy=True)
            return True
        except zmq.Again:
            return False


class Control:
    """The orchestrator's end of the control plane."""

    def __init__(self, ctx: zmq.Context, host: str, port: int = 0) -> None:
        self.sock = _tune(ctx.socket(zmq.ROUTER))
        self.sock.setsockopt(zmq.ROUTER_MANDATORY, 1)
        if port:
            self.sock.bind(f"tcp://{host}:{port}")
        else:
            self.sock.bind_to_random_port(f"tcp://{host}")
        self.endpoint: str = self.sock.getsockopt_string(zmq.LAST_ENDPOINT)

    def send(self, name: str, message: dict[str, Any]) -> None:
        self.sock.send_multipart([name.encode(), encode(message)])

    def receive(self, timeout: float) -> tuple[str, dict[str, Any]] | None:
        """(the sender's name, its message), or None after `timeout` seconds."""
        if not self.sock.poll(int(timeout * 1000)):
            return None
        parts = self.sock.recv_multipart()
        if len(parts) != 2:
            return None
        try:
            return parts[0].decode(), decode(parts[1])
        except (ValueError, UnicodeDecodeError, msgpack.ExtraData):
            return None


class Station:
    """A robot's end of the control plane ("robot-<id>"; an attacker's: "attacker")."""

    def __init__(self, ctx: zmq.Context, endpoint: str, name: str) -> None:
        self.sock = _tune(ctx.socket(zmq.DEALER))
        self.sock.setsockopt(zmq.IDENTITY, name.encode())
        self.sock.connect(endpoint)

    def send(self, message: dict[str, Any]) -> None:
        self.sock.send(encode(message))

    def receive(self, timeout: float) -> dict[str, Any] | None:
        if not self.sock.poll(int(timeout * 1000)):
            return None
        return decode(self.sock.recv())
