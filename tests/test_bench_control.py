"""``rtctl bench control``: every controller variant is timed, the figures are sane, bad input exits 2."""

from __future__ import annotations

import json
import math

from rtctl.cli import main
from rtctl.commands.bench_control import BUDGET_US
from rtctl.experiments.runner import VARIANTS


def test_bench_control_times_every_variant(capsys) -> None:
    assert main(["bench", "control", "--cycles", "300", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["budget_us"] == BUDGET_US == 20.0
    res = report["controllers"]
    assert list(res) == list(VARIANTS)
    for name, r in res.items():
        assert math.isfinite(r["median_us"]) and math.isfinite(r["p99_us"]), (name, r)
        assert r["median_us"] <= r["p99_us"], (name, r)
        # a real update call: a clock read pair alone costs ~0.1 µs; every controller does more
        assert r["median_us"] > 0.5, (name, r)
    assert main(["bench", "control", "--cycles", "300"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("controller update, 300 cycles each")
    assert [ln.split()[0] for ln in lines[2:]] == list(VARIANTS)


def test_bench_control_bad_cycles_exit_2(capsys) -> None:
    for bad in ("99", "20000000"):
        assert main(["bench", "control", "--cycles", bad]) == 2
        assert "--cycles must be in [100, 1e7]" in capsys.readouterr().err
