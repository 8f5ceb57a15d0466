"""What ``angleshift run`` checks before it starts, so that a link that cannot work is one line
at start rather than a retry loop: a udpin port another program holds, a host that does not
resolve, a serial device that is not there."""

from __future__ import annotations

import errno
import os
import socket


def link_problem(url: str) -> str | None:
    """Why the link ``url`` cannot be opened now, or None.

    pymavlink binds UDP with SO_REUSEADDR, which on Linux lets a second program share the port
    silently (the datagrams are then split between them), so the port is probed here without
    it."""
    if url.startswith("/"):
        device = url.partition(",")[0]
        if not os.path.exists(device):
            return f"serial device {device} does not exist"
        if not os.access(device, os.R_OK | os.W_OK):
            return f"serial device {device}: permission denied (add the user to 'dialout')"
        return None
    scheme, _, rest = url.partition(":")
    host, _, port_s = rest.rpartition(":")
    try:
        port = int(port_s)
        addr = socket.gethostbyname(host)
    except (ValueError, OSError):
        return f"host {host!r} does not resolve"
    if scheme not in ("udpin", "udp"):
        return None
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((addr, port))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            return f"UDP port {port} on {host} is in use by another program"
        if exc.errno == errno.EADDRNOTAVAIL:
            return f"{host} is not an address of this machine"
        if exc.errno == errno.EACCES:
            return f"UDP port {port}: permission denied (use a port above 1023)"
        return f"cannot listen on {host}:{port}: {exc.strerror}"
    finally:
        probe.close()
    return None
