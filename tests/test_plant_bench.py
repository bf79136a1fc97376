"""``rtctl bench plant``: runs, reports the figures the README quotes, rejects bad input (exit 2).
Timing values are reported, never asserted."""

from __future__ import annotations

import argparse
import json

import pytest

from rtctl.cli import UsageError
from rtctl.commands import bench_plant


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="rtctl bench")
    bench_plant.register_bench(parser.add_subparsers(dest="target"))
    return parser.parse_args(argv)


def test_bench_plant_json_reports_speed_and_frequencies(capsys) -> None:
    assert bench_plant.run(_parse(["plant", "--seconds", "0.2", "--json"])) == 0
    res = json.loads(capsys.readouterr().out)
    speed, nf = res["speed"], res["natural_frequencies"]
    for key in ("real_time_factor", "real_time_factor_cpu", "real_time_factor_median"):
        assert speed[key] > 0
    assert speed["simulated_s"] == pytest.approx(0.2)
    assert len(nf["formula_hz"]) == len(nf["linearised_hz"]) == 6
    assert nf["max_relative_difference"] < 0.10
    assert nf["heave_free_response_hz"] == pytest.approx(nf["heave_formula_hz"], rel=0.10)


def test_bench_plant_text_and_bad_input(capsys) -> None:
    assert bench_plant.run(_parse(["plant", "--seconds", "0.05"])) == 0
    assert "real-time factor" in capsys.readouterr().out
    with pytest.raises(UsageError, match="--seconds"):
        bench_plant.run(_parse(["plant", "--seconds", "0"]))
