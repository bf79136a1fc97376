"""Client side of the control socket: one request line out, one answer line back."""

from __future__ import annotations

import json
import socket
from typing import Any

__all__ = ["ControlClientError", "request"]


class ControlClientError(RuntimeError):
    """The daemon could not be reached or gave no valid answer (the message says which)."""


def request(path: str, req: dict[str, Any], timeout_s: float = 5.0) -> dict[str, Any]:
    """Send ``req`` (e.g. ``{"cmd": "status"}``) to the daemon at ``path``; return its answer object."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(timeout_s)
    try:
        try:
            s.connect(path)
        except FileNotFoundError:
            raise ControlClientError(f"no control socket at {path} (is the rtctl daemon running?)") from None
        except PermissionError:
            raise ControlClientError(f"permission denied on {path} (is your user in the socket's group?)") from None
        except ConnectionRefusedError:
            raise ControlClientError(f"nobody listens on {path} (the rtctl daemon is not running)") from None
        except OSError as exc:
            raise ControlClientError(f"cannot connect to {path}: {exc.strerror or exc}") from None
        try:
            s.sendall((json.dumps(req) + "\n").encode())
            buf = bytearray()
            while b"\n" not in buf:
                chunk = s.recv(65536)
                if not chunk:
                    break
                buf += chunk
        except TimeoutError:
            raise ControlClientError(f"no answer from {path} within {timeout_s:g} s") from None
        except OSError as exc:
            raise ControlClientError(f"{path}: {exc.strerror or exc}") from None
    finally:
        s.close()
    line = bytes(buf).split(b"\n", 1)[0]
    if not line:
        raise ControlClientError(f"{path}: the daemon closed the connection without an answer")
    try:
        answer = json.loads(line)
    except ValueError as exc:
        raise ControlClientError(f"{path}: invalid answer ({exc})") from None
    if not isinstance(answer, dict):
        raise ControlClientError(f"{path}: invalid answer (not an object)")
    return answer
