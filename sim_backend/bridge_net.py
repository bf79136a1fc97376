"""Loopback multicast for the emulated CAN bus (python-can's ``udp_multicast``).

In a bare network namespace loopback lacks the MULTICAST flag and 224.0.0.0/4 routes through the
default interface; as root we fix both (``ip link set lo multicast on``, ``ip route add
224.0.0.0/4 dev lo``) so that emulated CAN traffic never leaves the host.
"""

from __future__ import annotations

import os
import shutil
import subprocess

__all__ = ["ensure_loopback_multicast"]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=5)


def ensure_loopback_multicast(group: str = "239.74.163.2") -> str | None:
    """None when multicast to ``group`` is routed over loopback (set up here if needed and
    allowed), else the reason why it is not."""
    ip = shutil.which("ip")
    if ip is None:
        return "the ip command is not installed"
    route = _run(ip, "route", "get", group)
    if route.returncode == 0 and " dev lo" in route.stdout and "MULTICAST" in _run(ip, "link", "show", "lo").stdout:
        return None
    if os.geteuid() != 0:
        return f"multicast to {group} is not routed over loopback and fixing it needs root"
    _run(ip, "link", "set", "lo", "multicast", "on")
    if " dev lo" not in _run(ip, "route", "get", group).stdout:
        r = _run(ip, "route", "add", "224.0.0.0/4", "dev", "lo")
        if r.returncode != 0 and "File exists" not in r.stderr:
            return f"ip route add 224.0.0.0/4 dev lo failed: {r.stderr.strip()}"
    if " dev lo" not in _run(ip, "route", "get", group).stdout:
        return f"multicast to {group} still does not route over loopback"
    return None
