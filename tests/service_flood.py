"""Flood generators run in a separate process (a client on the same machine, not in the daemon).

usage: python service_flood.py unix PATH SECONDS
       python service_flood.py udp PORT COUNT
Prints one JSON line with what it sent (and, for udp, the replies it decoded).
"""

from __future__ import annotations

import json
import socket
import sys
import time

sys.path.insert(0, __file__.rsplit("/", 2)[0])

from rtctl.service import hostproto as hp  # noqa: E402

POSE = (0.01, -0.02, 0.03, 0.01, -0.02, 0.05)


def unix(path: str, seconds: float) -> dict:
    sent = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:  # connect, spray garbage and a huge line, hang up; 3 at a time
        socks = []
        for i in range(3):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                s.connect(path)
                s.sendall(b"\x00\x01garbage{]\n" * 20 + (b"y" * 300 if i == 0 else b""))
                sent += 1
            except OSError:
                pass
            socks.append(s)
        for s in socks:
            s.close()
        time.sleep(0.005)
    return {"sent": sent}


def udp(port: int, count: int) -> dict:
    addr = ("127.0.0.1", port)
    host = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    host.bind(("127.0.0.1", 0))
    host.setblocking(False)
    foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    foreign.bind(("127.0.0.2", 0))
    good = [hp.encode_command(hp.CMD_NEW_POSE, k, 1_000 * k + 1, POSE) for k in range(1, count + 1)]
    replies = []

    def drain() -> None:
        try:
            while True:
                replies.append(hp.decode_reply(host.recv(256)))
        except BlockingIOError:
            pass

    t0 = time.monotonic()
    for k, g in enumerate(good):
        host.sendto(g, addr)
        host.sendto(b"\xff" * (k % 100), addr)  # garbage of every length
        host.sendto(good[max(0, k - 3)], addr)  # duplicate (k < 3) or out of order
        foreign.sendto(g, addr)
        time.sleep(0.002)
        drain()
    elapsed = time.monotonic() - t0
    time.sleep(0.1)
    drain()
    last = replies[-1] if replies else None
    return {"elapsed_s": elapsed, "replies": len(replies),
            "last": None if last is None else {"state": last.state, "pose": list(last.pose),
                                               "sequence": last.sequence, "dropped": last.dropped}}


if __name__ == "__main__":
    kind = sys.argv[1]
    out = unix(sys.argv[2], float(sys.argv[3])) if kind == "unix" else udp(int(sys.argv[2]), int(sys.argv[3]))
    print(json.dumps(out), flush=True)
