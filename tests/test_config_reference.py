"""docs/config-reference.md is generated from the schema (every key with type, default, unit, range
and meaning) and must be what the generator writes now."""

from __future__ import annotations

from pathlib import Path

import pytest

from rtctl import config
from rtctl.config import reference

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "config-reference.md"


def _rows() -> dict[str, list[str]]:
    """key -> [type, default, unit, range, meaning] as the committed file shows them."""
    rows = {}
    for ln in DOC.read_text().splitlines():
        if ln.startswith("| `"):
            cells = [c.strip() for c in ln.strip("|").replace("\\|", "\x00").split("|")]
            cells = [c.replace("\x00", "|") for c in cells]
            rows[cells[0].strip("`")] = cells[1:]
    return rows


def _yaml_keys(d: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in d.items():
        path = f"{prefix}.{k}" if prefix else k
        out |= _yaml_keys(v, path) if isinstance(v, dict) else {path}
    return out


def test_committed_reference_is_what_the_schema_generates() -> None:
    assert DOC.read_text() == reference.markdown(), (
        f"docs/config-reference.md is stale: run `{reference.COMMAND}` and commit it")


def test_every_key_has_a_meaning_in_the_schema() -> None:
    missing = reference.undocumented()
    assert not missing, f"add doc= to these fields in rtctl/config/schema.py: {', '.join(missing)}"


def test_reference_lists_exactly_the_keys_of_the_default_rig() -> None:
    # independent of the schema walk: the keys of the built-in YAML
    assert set(_rows()) == _yaml_keys(config.default_dict())


@pytest.mark.parametrize("key, kind, default, unit, rng", [
    ("valve.rated_current_ma", "number", "40", "mA", "[0.1, 1000]"),
    ("control.pdgc.position_gain_per_s", "number", "25", "1/s", "(0, 200]"),
    ("executive.estop_action", "one of settle, disable, null", "settle", "", ""),
    ("driver.can.bitrate", "integer", "1000000", "bit/s", "[10000, 1e+06]"),
    ("calibration.reference_lengths_m", "list of 6 numbers or null", "null", "m", "[0.01, 20]"),
    ("service.host.enabled", "true or false", "false", "", ""),
])
def test_rows_show_what_the_loader_enforces(key, kind, default, unit, rng) -> None:
    row = _rows()[key]
    assert row[:4] == [kind, f"`{default}`", unit, rng] and row[4]
    if rng:   # the upper bound shown is the one the loader rejects beyond
        hi = float(rng.strip("[]()").split(",")[1])
        section, _, name = key.rpartition(".")
        override: dict = {}
        node = override
        for part in section.split("."):
            node = node.setdefault(part, {})
        node[name] = [hi * 2 + 1] * 6 if kind.startswith("list of 6") else hi * 2 + 1
        with pytest.raises(config.ConfigError, match=key.replace(".", r"\.")):
            config.load_dict(override)
