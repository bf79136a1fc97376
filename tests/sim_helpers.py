"""Shared set-up of the rtctl sim tests: one Experiment per call, on the default rig."""

from __future__ import annotations

from pathlib import Path

from rtctl import config
from rtctl.experiments.suite import Experiment


def experiment(tmp_path: Path, variants, dofs, seed: int = 0, **kw) -> Experiment:
    return Experiment(config.load(), variants, seed=seed, calibration_path=tmp_path / "calibration.yaml",
                      dofs=dofs, **kw)
