"""USB-serial adapters and the read budget: the serial driver asks for low-latency mode, and refuses
an adapter whose latency timer (FTDI default 16 ms) would still hold feedback past the budget."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from drivers import serial_bridge
from drivers.serial_bridge import SerialBridgeDriver, usb_latency_timer_ms
from rtctl.config import load_dict
from rtctl.driver import DriverInitError


def test_latency_timer_is_read_through_the_port_symlink(tmp_path: Path) -> None:
    dev = tmp_path / "dev"
    dev.mkdir()
    (dev / "ttyUSB7").touch()
    by_id = tmp_path / "usb-FTDI_FT232R-if00-port0"
    by_id.symlink_to(dev / "ttyUSB7")            # as /dev/serial/by-id/... names an adapter
    node = tmp_path / "sys/bus/usb-serial/devices/ttyUSB7"
    node.mkdir(parents=True)
    (node / "latency_timer").write_text("16\n")
    assert usb_latency_timer_ms(str(by_id), sysfs=tmp_path / "sys") == 16
    assert usb_latency_timer_ms(str(dev / "ttyUSB7"), sysfs=tmp_path / "sys") == 16
    master, slave = os.openpty()                 # a pty has no adapter behind it
    try:
        assert usb_latency_timer_ms(os.ttyname(slave), sysfs=tmp_path / "sys") is None
    finally:
        os.close(master)
        os.close(slave)


class _FakeAdapter:
    """pyserial's Serial on an FTDI adapter: 16 ms until low-latency mode is set (then 1 ms)."""

    timer_ms = 16
    accepts_low_latency = True
    calls: list = []

    def __init__(self, port, baudrate, **kwargs) -> None:
        self.port, self.closed = port, False

    def fileno(self) -> int:
        return -1

    def set_low_latency_mode(self, on: bool) -> None:
        type(self).calls.append(on)
        if not type(self).accepts_low_latency:
            raise ValueError("Failed to update ASYNC_LOW_LATENCY flag to True: [Errno 1] Operation not permitted")
        type(self).timer_ms = 1 if on else 16

    def reset_input_buffer(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


@pytest.fixture
def adapter(monkeypatch: pytest.MonkeyPatch) -> type[_FakeAdapter]:
    fake = type("Adapter", (_FakeAdapter,), {"timer_ms": 16, "accepts_low_latency": True, "calls": []})
    monkeypatch.setattr(serial_bridge.serial, "Serial", fake)
    monkeypatch.setattr(serial_bridge, "usb_latency_timer_ms", lambda port: fake.timer_ms)
    return fake


def _driver() -> SerialBridgeDriver:
    return SerialBridgeDriver(load_dict({"driver": {"backend": "serial"}}))


def test_open_sets_low_latency_mode(adapter: type[_FakeAdapter]) -> None:
    drv = _driver()
    drv._link_open()
    assert adapter.calls == [True]
    assert drv.low_latency_timer_ms == 1
    assert drv.port is not None and not drv.port.closed


def test_an_adapter_left_at_16_ms_is_refused_naming_the_budget(adapter: type[_FakeAdapter]) -> None:
    adapter.accepts_low_latency = False
    drv = _driver()
    with pytest.raises(DriverInitError, match=r"latency timer is 16 ms, longer than executive.period_s \+ "
                       r"driver.read_budget_ms \(1 \+ 0.8 ms\).*low-latency mode refused.*deploy/99-rtctl.rules"):
        drv._link_open()
    assert drv.port is None                      # closed again, not left half-open


def test_a_1_ms_timer_passes_and_a_2_ms_timer_does_not(adapter: type[_FakeAdapter]) -> None:
    # the answer has one period (1 ms) plus the read budget (0.8 ms) to arrive
    adapter.accepts_low_latency = False
    adapter.timer_ms = 1
    _driver()._link_open()
    adapter.timer_ms = 2
    with pytest.raises(DriverInitError, match="latency timer is 2 ms"):
        _driver()._link_open()
