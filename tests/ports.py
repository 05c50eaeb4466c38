"""A TCP port free on this host now, for a server a test starts (the Foxglove bridge, Ray)."""

import socket


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
