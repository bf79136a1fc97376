"""``rtctl bench descent``: the passive descent from many poses reports what docs/power-unit.md
quotes, and rejects bad input (exit 2 through the CLI: tests/test_cli_user_errors.py)."""

from __future__ import annotations

import argparse
import json
import math

import pytest

from rtctl.cli import UsageError
from rtctl.commands import bench_descent


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="rtctl bench")
    bench_descent.register_bench(parser.add_subparsers(dest="target"))
    return parser.parse_args(argv)


def test_bench_descent_json_counts_the_level_descents(capsys) -> None:
    assert bench_descent.run(_parse(["descent", "--workspace", "1", "--campaign", "2", "--json"])) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["workspace"]["runs"] == 1 and res["campaign"]["runs"] == 2
    camp = res["campaign"]
    assert camp["level"] + len(camp["hung"]) == camp["runs"]
    assert camp["limit_mps"] == pytest.approx(0.05)
    # a descent at 20 mm/s on the regulators, with its landing jolt: neither 0 nor a runaway
    assert 0.015 < camp["speed_median_mps"] <= camp["speed_max_mps"] < 0.2
    assert all(math.isfinite(v) for v in (camp["speed_median_mps"], camp["speed_max_mps"]))


def test_bench_descent_text_and_bad_input(capsys) -> None:
    assert bench_descent.run(_parse(["descent", "--workspace", "0", "--campaign", "1"])) == 0
    out = capsys.readouterr().out
    assert "campaign: " in out and "came down level" in out and "workspace:" not in out
    with pytest.raises(UsageError, match="--campaign"):
        bench_descent.run(_parse(["descent", "--campaign", "-3"]))
