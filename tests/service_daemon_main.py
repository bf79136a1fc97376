"""Run the Daemon around the FakeLoop in a subprocess (for the signal tests).

usage: python service_daemon_main.py SOCKET_PATH RAMP_S [ENGAGE]
Prints one JSON line per daemon event, flushing, and exits with the daemon's code.
"""

from __future__ import annotations

import json
import sys

sys.path.insert(0, __file__.rsplit("/", 1)[0])

from rtctl import config  # noqa: E402
from rtctl.service.loop_link import LoopLink  # noqa: E402
from rtctl.service.daemon import Daemon  # noqa: E402

from service_fakes import FakeLoop  # noqa: E402


def main() -> int:
    path, ramp = sys.argv[1], float(sys.argv[2])
    cfg = config.load_dict({"service": {"socket_path": path, "shutdown_timeout_s": 5.0,
                                        "status_period_s": 0.02}}).service
    link = LoopLink()
    loop = FakeLoop(link, ramp_s=ramp)

    class Loop:
        def start(self) -> None:
            loop.start()
            if len(sys.argv) > 3:
                link.submit("engage", source="test")

        def stop(self) -> None:
            loop.stop()
            print(json.dumps({"event": "loop_stopped", "transitions": loop.transitions}), flush=True)

    def log(event: str, fields: dict) -> None:
        print(json.dumps({"event": event, **fields}), flush=True)

    def reopen() -> None:
        print(json.dumps({"event": "hook_reopen"}), flush=True)

    return Daemon(cfg, link, Loop(), reopen_hooks=[reopen], log=log).run()


if __name__ == "__main__":
    sys.exit(main())
