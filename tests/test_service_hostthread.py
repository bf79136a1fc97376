"""The reader threads' shared start and stop (rtctl.service.hostthread): each host transport (UDP,
a serial line on a pty) starts its thread, answers while it runs, and on stop joins the thread and
closes what it opened, so that a restarted daemon can open it again."""

from __future__ import annotations

import os
import socket
import tty

from rtctl import config
from rtctl.service.hoststream import HostPoseSource, HostStreamReceiver
from rtctl.service.loop_link import LoopLink


def test_the_udp_receiver_starts_serves_and_stops_closing_its_socket() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        free = s.getsockname()[1]
    cfg = config.load_dict({"service": {"host": {"enabled": True, "port": free}}})
    link = LoopLink()
    rx = HostStreamReceiver(cfg.service.host, link, HostPoseSource(0.0))
    try:
        host, port = rx.start()
        assert rx._thread is not None and rx._thread.is_alive() and rx._thread.name == "rtctl-host-udp"
        assert port == free and rx.opened() == (host, port)
        thread = rx._thread
        rx.stop()
        assert not thread.is_alive() and rx._thread is None and rx.opened() is None
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind((host, port))          # closed: the port is free again
    finally:
        rx.stop()
        link.close()


def test_the_serial_reader_starts_and_stops_closing_its_line() -> None:
    from rtctl.service.hostserial import SerialHostReader

    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        cfg = config.load_dict({"service": {"host": {"enabled": True, "protocol": "template", "template": {
            "preset": "flypt-binary16", "transport": "serial", "serial_device": os.ttyname(slave)}}}})
        link = LoopLink()
        reader = SerialHostReader(HostStreamReceiver(cfg.service.host, link, HostPoseSource(0.0),
                                                     geometry=cfg.geometry))
        assert reader.start() == (os.ttyname(slave), cfg.service.host.template.baud)
        port, thread = reader._port, reader._thread
        assert thread.is_alive() and thread.name == "rtctl-host-serial" and port.is_open
        reader.stop()
        assert not thread.is_alive() and reader._thread is None and reader.opened() is None and not port.is_open
        link.close()
    finally:
        os.close(master)
        os.close(slave)
