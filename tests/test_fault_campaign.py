"""The fault campaign's representative subset (``rtctl sim faults --ci``): each case, injected while
ENGAGED in motion, latches the expected fault, ends in a controlled settle (or park) inside the
stroke with a complete record, no traceback, and a black box that reads back and ends at the
fault cycle. And the checker can fail: a settle without its brake, a black box not written."""

from __future__ import annotations

import dataclasses

import pytest

from rtctl.executive.telemetry import TelemetryWriter
from rtctl.experiments.campaign.cases import CASES, select
from rtctl.experiments.campaign.check import check
from rtctl.experiments.campaign.virtual import run_virtual

SUBSET = [c for c, _ in select(ci=True)]


def test_the_campaign_covers_the_issue() -> None:
    names = {c.name for c in CASES}
    assert len(CASES) >= 24
    for ch in ("length", "pressure"):
        assert {f"{ch}-stuck", f"{ch}-drop-zero", f"{ch}-drop-full", f"{ch}-spike"} <= names
    assert {"valve-stuck-open", "supply-loss", "external-leak", "payload+30%", "wire-drop", "wire-delay",
            "wire-corrupt", "wire-wrong_id", "wire-silent", "bridge-killed", "bridge-watchdog", "daemon-sigkill",
            "host-garbage", "host-flood", "host-silence", "socket-garbage", "socket-stalled", "overrun-storm",
            "sigterm", "sigterm-twice", "estop-settle", "estop-null", "estop-disable"} <= names
    # the power unit's (issue 24)
    assert {"pump-trip", "dump-stuck-closed", "gate-open", "oil-over-temperature", "runaway-leg",
            "hpu-low-accumulator", "hpu-precharge-lost"} <= names
    assert all("known_failures" not in c.options for c in CASES)
    assert 6 <= len(SUBSET) <= 10   # the representative subset stays a subset


def _assert_safe(row, case) -> None:
    assert not row.traceback, row.reasons
    if case.expect:
        assert row.fault in case.expect, row.reasons
    else:
        assert row.fault == "none", row.reasons
    assert row.end.startswith({"settle": "settled, valves off", "park": "parked (IDLE)",
                               "null": "held at null"}[case.end]), row.end
    assert row.stroke_kept, row.stroke_range_m
    assert row.record == "complete"
    assert row.blackbox == ("ok" if case.expect else "-"), row.blackbox
    # the open-loop settles too, since their brake (they rang at 55-60 mm/s against the 50 allowed)
    assert row.verdict == "PASS", row.reasons


@pytest.mark.parametrize("case", [c for c in SUBSET if c.family == "virtual"], ids=lambda c: c.name)
def test_a_case_in_virtual_time_ends_safely(tmp_path, case) -> None:
    _assert_safe(check(run_virtual(case, tmp_path)), case)


# No process case (rtctl serve, bridge-sim as subprocesses) is in the CI subset: none ran clean on
# the shared machine (docs/fault-campaign.md); `rtctl sim faults` runs them.


def _estop() -> object:
    return next(c for c in CASES if c.name == "estop-settle")


def test_the_checker_fails_a_settle_without_its_brake(tmp_path) -> None:
    """``settle_brake_time_s: 0`` stops the legs abruptly: the platform rings above the settle speed."""
    case = dataclasses.replace(_estop(), override={"executive": {"estop_action": "settle"},
                                                   "safety": {"settle_brake_time_s": 0.0}})
    row = check(run_virtual(case, tmp_path))
    assert row.verdict == "FAIL" and row.worst_speed_mps > row.speed_limit_mps
    assert [r for r in row.reasons if r.startswith("leg speed")], row.reasons


def test_the_checker_fails_a_black_box_not_written(tmp_path, monkeypatch) -> None:
    def refuse(self, path, rows, meta) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(TelemetryWriter, "_save", refuse)
    row = check(run_virtual(_estop(), tmp_path))
    assert row.verdict == "FAIL" and row.blackbox == "none", (row.blackbox, row.reasons)


def test_the_command_lists_the_cases_and_refuses_bad_options(capsys) -> None:
    from rtctl.cli import main

    assert main(["sim", "faults", "--list", "--backend", "can"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert listed and all(line.split()[1] == "can" for line in listed)
    assert {line.split()[0] for line in listed} == {c.name for c in CASES if "can" in c.backends}
    assert main(["sim", "faults", "--case", "no-such-case", "--list"]) == 2
    assert "no campaign case matches --case ['no-such-case']" in capsys.readouterr().err
    assert main(["sim", "step", "--ci"]) == 2
    assert "--ci: only with 'faults'" in capsys.readouterr().err
