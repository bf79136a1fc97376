"""Who may make the daemon write where: a control-socket client names a recording by a plain name only;
it lands in telemetry.record_dir, never overwrites a file or follows a symlink, and is created 0640."""

from __future__ import annotations

import io
import os
import stat

import pytest

from rtctl import config
from rtctl.commands.serve import Recorder, record_directory
from rtctl.executive.telemetry import EventLog, Ring, TelemetryWriter
from rtctl.service.loop_link import LoopLink
from rtctl.service.client import request
from rtctl.service.control import BadRequest, ControlServer, parse_request
from rtctl.service.paths import NAME_RULE, ClientPathError, check_client_name, resolve_client_path

REFUSED = ["/etc/x", "../x", "..", ".", ".hidden", "a/b", "a/../../b", "", "x" * 101, "a\0b", "a\nb", "a b",
           "r\u00e9c", "~root", "a\\b", "C:x"]
ACCEPTED = ["run1", "r", "x" * 100, "run-2026-12-17T10.00", "A_b-c.d", "0", "-x", "_"]


@pytest.fixture
def umask022():
    old = os.umask(0o022)
    yield
    os.umask(old)


@pytest.fixture
def recorder(tmp_path, umask022):
    ring = Ring(64)
    writer = TelemetryWriter(ring, EventLog(16), tmp_path / "bb", stream=io.StringIO())
    rec_dir = tmp_path / "state" / "recordings"
    yield Recorder(writer, rec_dir), writer, rec_dir
    writer.stop_recording()


def _files(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if not p.is_dir())


@pytest.mark.parametrize("name", REFUSED)
def test_names_that_break_the_rule_are_refused_naming_it(name, tmp_path) -> None:
    with pytest.raises(ClientPathError) as exc:
        resolve_client_path(name, tmp_path, "record: path")
    assert str(exc.value).startswith("record: path ") and NAME_RULE in str(exc.value)


@pytest.mark.parametrize("name", ACCEPTED)
def test_plain_names_resolve_directly_inside_the_directory(name, tmp_path) -> None:
    p = resolve_client_path(name, tmp_path / "d" / ".." / "d")
    assert p.parent == (tmp_path / "d").resolve() and p.name == name
    assert check_client_name(name) == name


def test_non_string_names_are_refused() -> None:
    for bad in (5, None, ["a"], {"a": 1}):
        with pytest.raises(ClientPathError, match="must be a string"):
            check_client_name(bad, "record: path")


def test_recording_goes_to_the_record_dir_mode_0640_and_is_never_overwritten(recorder, tmp_path) -> None:
    from rtctl.executive.telemetry import load_recording

    rec, writer, rec_dir = recorder
    ok, text = rec("start", "run1")
    assert ok and text == f"recording to {rec_dir.resolve() / 'run1.parquet'}"
    assert stat.S_IMODE((rec_dir / "run1.arrows").stat().st_mode) == 0o640  # the journal while it runs
    writer.ring.next_row()[:] = 7.0
    writer.ring.commit()
    assert rec("stop", None) == (True, f"recorded to {rec_dir.resolve() / 'run1.parquet'}")
    assert stat.S_IMODE((rec_dir / "run1.parquet").stat().st_mode) == 0o640
    before = (rec_dir / "run1.parquet").read_bytes()
    assert load_recording(rec_dir / "run1.parquet").rows.shape == (1, writer.ring.width)
    ok, text = rec("start", "run1")
    assert not ok and "run1.parquet exists; recordings are never overwritten" in text
    assert writer.recording is None
    assert (rec_dir / "run1.parquet").read_bytes() == before
    # a journal left behind (a killed writer): still refused, and no Parquet file is left half-made
    (rec_dir / "run2.arrows").write_bytes(b"journal")
    ok, text = rec("start", "run2")
    assert not ok and "run2.arrows exists" in text and not (rec_dir / "run2.parquet").exists()
    assert (rec_dir / "run2.arrows").read_bytes() == b"journal"


def test_a_client_cannot_write_outside_the_record_dir(recorder, tmp_path) -> None:
    rec, writer, rec_dir = recorder
    rec_dir.mkdir(parents=True)
    target = tmp_path / "victim"
    target.write_text("keep")
    for name in (str(target), "../victim", "../../x", "/etc/x"):
        ok, text = rec("start", name)
        assert not ok and NAME_RULE in text, text
    # a symlink planted under a plain name is not followed
    (rec_dir / "evil.parquet").symlink_to(target)
    (rec_dir / "evil.arrows").symlink_to(tmp_path / "made-by-daemon")
    ok, text = rec("start", "evil")
    assert not ok and "evil.parquet exists" in text
    assert target.read_text() == "keep" and not (tmp_path / "made-by-daemon").exists()
    assert writer.recording is None
    assert _files(tmp_path) == ["state/recordings/evil.arrows", "state/recordings/evil.parquet", "victim"]


def test_default_names_never_collide(recorder) -> None:
    rec, writer, rec_dir = recorder
    names = []
    for _ in range(3):  # within one second: the same timestamp, so -2, -3
        ok, text = rec("start", None)
        assert ok, text
        names.append(writer.recording.name)
        rec("stop", None)
    assert len(set(names)) == 3 and all(n.startswith("record-") for n in names)
    assert len(list(rec_dir.glob("*.parquet"))) == 3


def test_sighup_rotation_skips_taken_names(recorder) -> None:
    rec, writer, rec_dir = recorder
    assert rec("start", "run")[0]
    (rec_dir / "run-1.arrows").write_text("someone else's")
    rec.reopen()
    assert writer.recording == rec_dir.resolve() / "run-2.parquet"
    assert (rec_dir / "run-1.arrows").read_text() == "someone else's"


def test_record_dir_default_is_the_state_directory(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("STATE_DIRECTORY", f"{tmp_path}/a:{tmp_path}/b")
    assert record_directory(None) == tmp_path / "a"
    monkeypatch.delenv("STATE_DIRECTORY")
    monkeypatch.chdir(tmp_path)
    assert record_directory(None) == tmp_path
    assert record_directory("rec") == tmp_path / "rec"
    assert config.load_dict().telemetry.record_dir is None
    assert config.load_dict({"telemetry": {"record_dir": "/srv/rec"}}).telemetry.record_dir == "/srv/rec"
    for bad in ("", 5, "a\0b"):
        with pytest.raises(config.ConfigError, match="telemetry.record_dir"):
            config.load_dict({"telemetry": {"record_dir": bad}})


def test_parse_request_refuses_paths_and_stray_fields() -> None:
    assert parse_request(b'{"cmd": "record", "action": "start", "path": "run1"}') == (
        "record", {"action": "start", "path": "run1"})
    assert parse_request(b'{"cmd": "record", "action": "stop"}') == ("record", {"action": "stop", "path": None})
    cases = {
        b'{"cmd": "record", "action": "start", "path": "/etc/x"}': NAME_RULE,
        b'{"cmd": "record", "action": "start", "path": "../x"}': NAME_RULE,
        b'{"cmd": "record", "action": "stop", "path": "x"}': "stop takes no path",
        b'{"cmd": "status", "path": "x"}': "status: unknown field 'path'",
        b'{"cmd": "engage", "action": "start"}': "engage: unknown field 'action'",
        b'[' * 100_000: "nested too deeply",
    }
    for line, reason in cases.items():
        with pytest.raises(BadRequest) as exc:
            parse_request(line)
        assert reason in str(exc.value), (line[:60], str(exc.value))


def test_over_the_socket_the_refusal_names_the_rule_and_nothing_is_written(recorder, tmp_path) -> None:
    rec, writer, rec_dir = recorder
    cfg = config.load_dict({"service": {"socket_path": str(tmp_path / "ctl.sock")}}).service
    link = LoopLink()
    server = ControlServer(cfg, link, record=rec)
    server.start()
    try:
        for path in ("/etc/x", "../x", str(tmp_path / "x")):
            a = request(cfg.socket_path, {"cmd": "record", "action": "start", "path": path})
            assert a["ok"] is False and a["cmd"] == "record" and NAME_RULE in a["error"], a
        a = request(cfg.socket_path, {"cmd": "record", "action": "start", "path": "run1"})
        assert a["ok"] and str(rec_dir.resolve() / "run1.parquet") in a["detail"]
        assert request(cfg.socket_path, {"cmd": "record", "action": "stop"})["ok"]
        a = request(cfg.socket_path, {"cmd": "record", "action": "start", "path": "run1"})
        assert a["ok"] is False and "never overwritten" in a["error"]
    finally:
        server.stop()
        link.close()
    assert _files(tmp_path) == ["state/recordings/run1.parquet"]
