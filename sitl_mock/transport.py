"""The mock's links: where its MAVLink bytes go, from a URL as pymavlink spells it.

``udpin:HOST:PORT`` listens on HOST:PORT and answers whoever has sent to it. The mock opens that
socket itself rather than through pymavlink, which sets SO_REUSEADDR on it: on Linux that lets
a second UDP socket bind the same port silently, so two mocks would share one address and a
busy port would go unnoticed. Without it a busy port is an error at once, and a stopped mock's
port is free again as soon as its socket is closed (UDP has no TIME_WAIT), so a new mock can
take over the address mid-flight. The other forms (``udpout:``, ``udp:``, ``tcp:``,
``tcpin:``, a serial device) are pymavlink's connections.

A URL that names no usable link raises :class:`LinkError` (a ValueError) with one line.
"""

from __future__ import annotations

import contextlib
import os
import socket
from typing import Protocol

from pymavlink import mavutil

MAX_PEERS = 8
"""A udpin link answers at most this many senders, the most recent ones."""

_NETWORK = ("udpin", "udpout", "udp", "tcp", "tcpin")
FORMS = "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device"


class LinkError(ValueError):
    """A --connect URL that cannot be opened; one line naming it and why."""


class Transport(Protocol):
    fd: int

    def recv(self) -> bytes: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class UdpServer:
    """A bound UDP socket answering every recent sender (pymavlink's ``udpin:`` behaviour)."""

    udp_server = True

    def __init__(self, host: str, port: int) -> None:
        self.port = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.port.bind((host, port))
        except OSError:
            self.port.close()
            raise
        self.port.setblocking(False)
        self.fd = self.port.fileno()
        self.clients: dict[tuple[str, int], None] = {}
        """Peers in the order they last sent (a dict as an ordered set)."""

    def recv(self) -> bytes:
        try:
            data, peer = self.port.recvfrom(65535)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return b""
        self.clients.pop(peer, None)
        self.clients[peer] = None
        while len(self.clients) > MAX_PEERS:
            del self.clients[next(iter(self.clients))]
        return data

    def write(self, data: bytes) -> None:
        for peer in list(self.clients):
            # A peer that went away, or a full buffer, loses this datagram, as UDP would.
            with contextlib.suppress(OSError):
                self.port.sendto(data, peer)

    def close(self) -> None:
        self.port.close()


def _host_port(url: str, scheme: str, rest: str) -> tuple[str, int]:
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise LinkError(f"--connect {url!r}: expected {scheme}:HOST:PORT with a port 0-65535")
    try:
        socket.getaddrinfo(host, int(port_text), socket.AF_INET)
    except (socket.gaierror, UnicodeError):
        raise LinkError(f"--connect {url!r}: cannot resolve host {host!r}") from None
    return host, int(port_text)


def open_transport(url: str) -> Transport:
    """Open the link named by ``url``; LinkError (one line) if it cannot be."""
    scheme, sep, rest = url.partition(":")
    if "\x00" in url:
        raise LinkError(f"--connect {url!r}: not a usable link")
    if sep and scheme in _NETWORK:
        host, port = _host_port(url, scheme, rest)
        if scheme in ("udpin", "udp"):
            try:
                return UdpServer(host, port)
            except OSError as exc:
                raise LinkError(f"--connect {url!r}: {os.strerror(exc.errno or 0)}") from None
    elif not (url.startswith("/dev/") or url.upper().startswith("COM")):
        raise LinkError(f"--connect {url!r}: not a link (use {FORMS})")
    try:
        # Only its transport is used: frames are packed and parsed by the endpoint's codecs.
        return mavutil.mavlink_connection(url, autoreconnect=True)
    except Exception as exc:  # pymavlink raises what its transport raises: say it in one line
        errno = getattr(exc, "errno", None)
        reason = os.strerror(errno) if isinstance(errno, int) and errno else str(exc)
        first = reason.splitlines()[0] if reason.strip() else type(exc).__name__
        raise LinkError(f"--connect {url!r}: {first}") from None
