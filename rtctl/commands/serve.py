"""``rtctl serve [--config FILE]``: the daemon (what deploy/rtctl.service runs).

The executive of ``rtctl run`` without its script: it waits in IDLE for ``engage`` / ``park`` /
``reset`` / ``estop`` / ``record`` on the control socket or ENGAGE / PARK / NEW_POSE on the host UDP
stream, tracks the host's poses while engaged (or holds neutral without a host stream), and parks on
SIGTERM. With no config it serves the embedded simulated rig in real time. ``--http [ADDR:]PORT`` (or
``service.http.enabled``) adds the web dashboard (docs/dashboard.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

from rtctl import config as rconfig

EXIT_SOCKET_FAILED = 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run as a daemon: control loop, control socket, host UDP stream, sd_notify",
                       description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--config", help="rig config YAML (merged over the built-in default); default: simulated rig")
    p.add_argument("--calibration", help="valve null calibration file (overrides control.calibration_file)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated plant (default 0)")
    p.add_argument("--socket", metavar="PATH", help="control socket path (overrides service.socket_path)")
    p.add_argument("--host-port", type=int, metavar="PORT", help="host UDP port (overrides service.host.port and "
                   "enables the host stream)")
    p.add_argument("--host-protocol", metavar="NAME", help="what the host speaks: rtctl, moog-2000e, moog-mbe or "
                   "template (overrides service.host.protocol and enables the host interface)")
    p.add_argument("--http", metavar="[ADDR:]PORT", help="serve the web dashboard on PORT (address default "
                   "service.http.address, 127.0.0.1); overrides service.http and enables it")
    p.set_defaults(func=run)


class ExecutiveLoop:
    """Runs an :class:`~rtctl.executive.loop.Executive` on its own thread (the daemon's ``Loop``)."""

    def __init__(self, ex: Any) -> None:
        self.ex = ex
        self.error: BaseException | None = None
        self._thread: threading.Thread | None = None

    def _run(self) -> None:
        try:
            self.ex.run()
        except BaseException as exc:  # noqa: BLE001 - reported by the daemon, never a silent death
            self.error = exc
            # a crash inside the loop is a bug: the black box is written by the executive, and the
            # traceback goes to the journal (stderr) for the report
            import structlog

            structlog.get_logger("rtctl.serve").error("loop_crashed", error=f"{type(exc).__name__}: {exc}",
                                                      exc_info=True)

    def start(self) -> None:
        self.ex.start()  # driver up and kernels compiled before the thread: errors surface here
        self._thread = threading.Thread(target=self._run, name="rtctl-loop", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self.ex.stop()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self.ex.shutdown()

    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()


def record_directory(record_dir: str | None) -> Path:
    """``telemetry.record_dir`` made absolute; null: the state directory.

    The state directory is systemd's ``$STATE_DIRECTORY`` (``StateDirectory=rtctl`` in
    deploy/rtctl.service: /var/lib/rtctl; its first entry if several), else the working directory.
    """
    if record_dir is None:
        state = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
        record_dir = state or "."
    return Path(record_dir).absolute()


class Recorder:
    """``record start|stop`` and SIGHUP on the telemetry writer, from service threads.

    A client names a recording by a plain name only (:func:`rtctl.service.paths.resolve_client_path`);
    it goes to ``directory`` (``telemetry.record_dir``) and never overwrites a file. Refusals name
    the rule.
    """

    _MAX_TRIES = 1000  # default names: suffixes tried before giving up

    def __init__(self, writer: Any, directory: Path) -> None:
        self.writer = writer
        self.directory = directory
        self._lock = threading.Lock()

    def __call__(self, action: str, path: str | None) -> tuple[bool, str]:
        from rtctl.service.paths import ClientPathError, resolve_client_path

        with self._lock:
            current = self.writer.recording
            if action == "start":
                if current is not None:
                    return False, f"already recording to {current}; record stop first"
                try:
                    if path is None:
                        p = self._start_free(self.directory / time.strftime("record-%Y%m%dT%H%M%SZ", time.gmtime()))
                    else:
                        p = self.writer.start_recording(resolve_client_path(path, self.directory, "record: path"),
                                                        overwrite=False)
                except ClientPathError as exc:
                    return False, str(exc)
                except FileExistsError as exc:
                    return False, (f"record: {exc.filename} exists; recordings are never overwritten: "
                                   "choose another name")
                except OSError as exc:
                    return False, f"record: cannot create the recording in {self.directory}: {exc.strerror or exc}"
                return True, f"recording to {p}"
            if current is None:
                return False, "not recording"
            p = self.writer.stop_recording()
            return True, f"recorded to {p}"

    def _start_free(self, stem: Path) -> Path:
        """Start recording at ``stem``, or ``stem-2``, ``stem-3``, ... if taken (never overwrites)."""
        for k in range(1, self._MAX_TRIES + 1):
            try:
                return self.writer.start_recording(stem if k == 1 else stem.with_name(f"{stem.name}-{k}"),
                                                   overwrite=False)
            except FileExistsError:
                continue
        raise FileExistsError(errno.EEXIST, "every name tried is taken", f"{stem}-{self._MAX_TRIES}")

    def reopen(self) -> None:
        """SIGHUP: continue a running recording in its next part (as at ``telemetry.max_file_mb``)."""
        with self._lock:
            self.writer.rotate()


def rig_info(cfg: Any, ex: Any) -> dict[str, Any]:
    """What the dashboard draws: joints (m; upper in the body frame, lower in the base frame), stroke,
    neutral and park poses (m, rad), state and fault names by code."""
    from rtctl.executive.states import Fault, State

    g = cfg.geometry
    return {"rig_id": cfg.rig_id, "upper_joints_m": ex.A.T.tolist(), "lower_joints_m": ex.B.T.tolist(),
            "length_min_m": g.length_min_m, "length_max_m": g.length_max_m,
            "neutral_pose_m_rad": list(cfg.executive.neutral_pose_m_rad), "park_pose_m_rad": ex.park_pose.tolist(),
            "states": {int(s): s.name for s in State}, "faults": {int(f): f.name for f in Fault}}


def runtime_paths(svc: Any) -> Any:
    """``svc`` with a null socket path or token file put in the runtime directory
    (:mod:`rtctl.service.runtime`), created when needed; the choice is printed on stderr."""
    from rtctl.cli import UsageError
    from rtctl.service import runtime

    if svc.socket_path is not None and (svc.http.token_file is not None or not svc.http.enabled):
        return svc
    try:
        d = runtime.runtime_dir()
    except runtime.RuntimeDirError as exc:
        raise UsageError(str(exc)) from None
    print(f"rtctl serve: runtime directory {d.describe()}", file=sys.stderr)
    if svc.socket_path is None:
        svc = dataclasses.replace(svc, socket_path=str(d.path / runtime.SOCKET_NAME))
    if svc.http.token_file is None:
        svc = dataclasses.replace(svc, http=dataclasses.replace(svc.http, token_file=str(d.path / runtime.TOKEN_NAME)))
    return svc


def host_options(cfg: Any, ex: Any) -> dict[str, Any]:
    """What the host receiver needs of the executive: its newest-cycle slot (replies), its platform's
    FK (LENGTH mode), the geometry (actuator space); a washout filter for MDA mode when there is one."""
    from rtctl.service.hosts.effects import generator_bounds
    from rtctl.service.hosts.route import fk_solver

    return {"latest": ex.latest, "fk": fk_solver(ex.platform, cfg), "geometry": cfg.geometry,
            "loop_clock": ex.clock, "effect_bounds": generator_bounds(cfg.control.motion)}


def run(args: argparse.Namespace) -> int:
    from rtctl.cli import UsageError
    from rtctl.build import build_executive
    from rtctl.service.loop_link import LoopLink
    from rtctl.service.control import ControlSocketError
    from rtctl.service.daemon import EVENT_LEVELS, Daemon
    from rtctl.service.hoststream import HostPoseSource, HostSetpointSource

    cfg = rconfig.load(args.config)
    svc = cfg.service
    if args.socket:
        svc = dataclasses.replace(svc, socket_path=args.socket)
    if args.host_port is not None:
        if not 0 < args.host_port < 65536:
            raise UsageError(f"--host-port must be in [1, 65535], got {args.host_port}")
        svc = dataclasses.replace(svc, host=dataclasses.replace(svc.host, port=args.host_port, enabled=True))
    if args.host_protocol is not None:
        from rtctl.service.hosts import PROTOCOLS

        if args.host_protocol not in PROTOCOLS:
            raise UsageError(f"--host-protocol {args.host_protocol!r} is not one of {', '.join(PROTOCOLS)}")
        svc = dataclasses.replace(svc, host=dataclasses.replace(svc.host, protocol=args.host_protocol, enabled=True))
    if args.http is not None:
        from rtctl.service.web import parse_http_address

        try:
            address, port = parse_http_address(args.http, svc.http.address)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        svc = dataclasses.replace(svc, http=dataclasses.replace(svc.http, address=address, port=port, enabled=True))
    svc.validate("service")  # --socket is checked like service.socket_path
    svc = runtime_paths(svc)
    ex, plant, note = build_executive(cfg, seed=args.seed, calibration=args.calibration, log_stream=sys.stdout,
                                      script=False)
    link = LoopLink()
    host = HostPoseSource.from_config(svc.host, cfg.control.motion) if svc.host.enabled else None
    ex.source = HostSetpointSource(host) if host is not None else None
    # the MDA mode (rtctl/executive/mda.py): the host interface's MDA commands through this washout;
    # its parameters on the control socket's and the dashboard's `cueing` request
    from rtctl.executive.mda import HostWashout

    mda = HostWashout(cfg)
    ex.link = link
    recorder = Recorder(ex.writer, record_directory(cfg.telemetry.record_dir))

    from rtctl.executive.states import State

    def down() -> bool:  # parked, or faulted with the settle over (valves disabled)
        st = ex.state
        return st in (State.IDLE, State.POWER_UP) or (st is State.FAULT and not ex.driver.valves_enabled)

    def log(event: str, fields: dict[str, Any]) -> None:
        getattr(ex.writer.log, EVENT_LEVELS.get(event, "info"))(event, **fields)

    daemon = Daemon(svc, link, ExecutiveLoop(ex), host_source=host, reopen_hooks=[recorder.reopen], log=log,
                    record=recorder, calibration=note, down=down, ring=ex.ring, rig=rig_info(cfg, ex),
                    period_s=ex.period_s, host_options={**host_options(cfg, ex), "washout": mda},
                    cueing=mda.control)
    try:
        return daemon.run()
    except (ControlSocketError, OSError) as exc:
        print(f"rtctl serve: error: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_SOCKET_FAILED
    finally:
        link.close()
