"""socketcan: python-can cannot set the interface's bitrate, so the driver checks it against
driver.can.bitrate and refuses a mismatch; deploy/80-rtctl-can.network brings the interface up."""

from __future__ import annotations

import configparser
import shutil
from pathlib import Path

import pytest

from drivers import can_bridge
from drivers.can_bridge import CanBridgeDriver, check_socketcan, socketcan_link
from rtctl.config import ConfigError, load_dict
from rtctl.driver import DriverInitError

ROOT = Path(__file__).resolve().parents[1]


def _can0(bitrate: int | None = 1_000_000, *, data_bitrate: int | None = None, up: bool = True,
          kind: str = "can") -> dict:
    """What `ip -details -json link show can0` prints for a CAN interface (iproute2's iplink_can.c keys)."""
    data: dict = {"ctrlmode": ["FD"] if data_bitrate else [], "state": "ERROR-ACTIVE", "restart_ms": 100}
    if bitrate is not None:
        data["bittiming"] = {"bitrate": bitrate, "sample_point": "0.875", "tq": 25, "prop_seg": 17,
                             "phase_seg1": 17, "phase_seg2": 5, "sjw": 1}
    if data_bitrate is not None:
        data["data_bittiming"] = {"bitrate": data_bitrate, "sample_point": "0.750"}
    flags = ["NOARP", "UP", "LOWER_UP", "ECHO"] if up else ["NOARP", "ECHO"]
    return {"ifindex": 3, "ifname": "can0", "flags": flags, "mtu": 72 if data_bitrate else 16,
            "operstate": "UP" if up else "DOWN", "link_type": "can",
            "linkinfo": {"info_kind": kind, **({"info_data": data} if kind == "can" else {})}}


def _can(**can) -> object:
    return load_dict({"driver": {"backend": "can", "can": {"interface": "socketcan", "channel": "can0", **can}}})


def test_interface_at_the_configured_bitrate_passes() -> None:
    check_socketcan(_can().driver.can, _can0(1_000_000))
    check_socketcan(_can(fd=True).driver.can, _can0(1_000_000, data_bitrate=5_000_000))
    check_socketcan(_can(bitrate=500_000).driver.can, _can0(bitrate=None, kind="vcan"))   # virtual: no bit timing
    check_socketcan(_can().driver.can, None)                                               # unknown: python-can says


@pytest.mark.parametrize("cfg, link, key, words", [
    (dict(bitrate=500_000), _can0(1_000_000), "driver.can.bitrate", "500000 bit/s, but can0 runs at 1000000 bit/s"),
    (dict(), _can0(None), "driver.can.bitrate", "1000000 bit/s, but can0 has no bitrate set"),
    (dict(fd=True), _can0(1_000_000, data_bitrate=2_000_000), "driver.can.data_bitrate",
     "runs its data phase at 2000000 bit/s"),
    (dict(fd=True), _can0(1_000_000), "driver.can.data_bitrate", "can0 is not in CAN FD mode"),
    (dict(), _can0(1_000_000, up=False), "driver.can.channel", "can0 is down"),
])
def test_a_mismatch_is_refused_naming_the_key_and_the_networkd_file(cfg, link, key, words) -> None:
    with pytest.raises(ConfigError) as err:
        check_socketcan(_can(**cfg).driver.can, link)
    assert err.value.key == key and words in str(err.value)
    assert "80-rtctl-can.network" in str(err.value)


def test_the_driver_refuses_to_open_at_the_wrong_bitrate(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(can_bridge, "socketcan_link", lambda channel: _can0(500_000))
    with pytest.raises(DriverInitError, match=r"driver.can.bitrate: 1000000 bit/s, but can0 runs at 500000 bit/s"):
        CanBridgeDriver(_can())._link_open()


@pytest.mark.skipif(shutil.which("ip") is None, reason="iproute2's ip is not installed")
def test_socketcan_link_reads_ip_json() -> None:
    lo = socketcan_link("lo")
    assert lo is not None and lo["ifname"] == "lo"
    check_socketcan(_can().driver.can, lo)                  # not a CAN interface: nothing to check
    assert socketcan_link("no-such-if0") is None


def test_networkd_file_brings_up_the_default_channel_at_the_default_bitrate() -> None:
    text = (ROOT / "deploy" / "80-rtctl-can.network").read_text()
    ini = configparser.ConfigParser(strict=False, comment_prefixes=("#",), interpolation=None)
    ini.optionxform = str
    ini.read_string(text)
    cc = load_dict().driver.can
    assert ini["Match"]["Name"] == cc.channel
    assert int(ini["CAN"]["BitRate"]) == cc.bitrate
    assert ini["Link"]["RequiredForOnline"] == "no"
    fd_lines = dict(ln.lstrip("#").split("=", 1) for ln in text.splitlines() if ln.startswith("#DataBitRate="))
    assert int(fd_lines["DataBitRate"]) == cc.data_bitrate    # the FD lines to uncomment match too
