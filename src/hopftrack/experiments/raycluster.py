"""Joining Ray for ``ablate`` and ``sweep``: the address checked up front with a short timeout
(Ray itself retries for minutes, or raises a traceback on a malformed address), and ``ray.init``'s
failures as one line."""

from __future__ import annotations

import os
import socket

from hopftrack.errors import UsageError

#: Seconds an explicit address has to accept a TCP connection.
CONNECT_TIMEOUT_S = 5.0


def check_address(address: str | None, flag: str = "--address") -> None:
    """``--address``: None (a local cluster; then ``RAY_ADDRESS``, which ``ray.init`` would
    use, is checked in its place), ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``; an explicit
    address must accept a TCP connection within CONNECT_TIMEOUT_S."""
    if address is None:
        env = os.environ.get("RAY_ADDRESS")
        if env is not None:
            check_address(env.strip() or "''", "RAY_ADDRESS (environment)")
        return
    if address == "auto":
        return
    target = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536 or any(c.isspace() for c in host):
        raise UsageError(f"{flag} {address!r}: give auto, HOST:PORT or ray://HOST:PORT")
    try:
        conn = socket.create_connection((host or "127.0.0.1", int(port)), timeout=CONNECT_TIMEOUT_S)
    except (OSError, UnicodeError) as exc:
        raise UsageError(f"{flag} {address!r}: nothing answers there within {CONNECT_TIMEOUT_S:g} s "
                         f"({getattr(exc, 'strerror', None) or exc})") from None
    with conn:
        if not speaks_grpc(conn):
            raise UsageError(f"{flag} {address!r}: something accepts connections there but gives no gRPC "
                             f"(HTTP/2) answer within {CONNECT_TIMEOUT_S:g} s; it is not a Ray cluster")


#: The HTTP/2 client connection preface (RFC 9113, 3.4).
_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"


def speaks_grpc(conn: socket.socket) -> bool:
    """Ray's GCS and client servers are gRPC: an HTTP/2 server's first frame is SETTINGS (type 4).
    Something else on the port (or a proxy that accepts every connection) never sends one, and
    ``ray.init`` would wait on it for long."""
    try:
        conn.sendall(_PREFACE)
        head = b""
        while len(head) < 9:
            chunk = conn.recv(9 - len(head))
            if not chunk:
                return False
            head += chunk
    except OSError:
        return False
    return head[3] == 0x04


def join(address: str | None, **kwargs) -> None:
    """``ray.init(address, **kwargs)``; a cluster that cannot be joined is one UsageError line.
    No address and ``RAY_ADDRESS`` set: that cluster is joined (as ``ray.init`` does), with its own
    CPUs (``num_cpus`` dropped: Ray refuses it for an existing cluster)."""
    import ray

    if address is None and os.environ.get("RAY_ADDRESS"):  # ray.init would join it: say so, size nothing
        address = os.environ["RAY_ADDRESS"]
        kwargs["num_cpus"] = None
    try:
        ray.init(address=address, **kwargs)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        where = address if address is not None else os.environ.get("RAY_ADDRESS", "a local cluster")
        raise UsageError(f"--address {where!r}: cannot join a Ray cluster there "
                         f"({str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__})") from None
