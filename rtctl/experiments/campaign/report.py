"""The campaign's table: Markdown (mm, mm/s, degrees, ms: the edge) and JSON (SI, units in keys)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from .check import Row

__all__ = ["markdown", "write"]


def _f(x: float | None, scale: float, fmt: str) -> str:
    return "-" if x is None else format(x * scale, fmt)


def markdown(rows: list[Row], header: str = "") -> str:
    out = [header] if header else []
    out.append("| case | backend | injected | expected | latched | detect ms | worst leg speed after the "
               "brake, mm/s (limit) | stroke kept (min..max m) | tilt in settle ° | black box | record | end | "
               "traceback | verdict |")
    out.append("|" + "---|" * 14)
    for r in rows:
        speed = "-" if r.worst_speed_mps is None else \
            f"{r.worst_speed_mps * 1e3:.0f} {r.speed_source} ({r.speed_limit_mps * 1e3:.0f}{'' if r.fault not in ('none', '-') else ', park'})"
        stroke = "-" if r.stroke_kept is None else \
            f"{'yes' if r.stroke_kept else 'NO'} ({r.stroke_range_m[0]:.4f}..{r.stroke_range_m[1]:.4f})"
        out.append(f"| {r.case} | {r.backend} | {r.what} | {r.expected} | {r.fault} | {_f(r.detection_s, 1e3, '.0f')} | "
                   f"{speed} | {stroke} | {_f(r.tilt_max_rad, 180 / math.pi, '.1f')} | {r.blackbox} | {r.record} | "
                   f"{r.end} | {'YES' if r.traceback else 'no'} | **{r.verdict}** |")
    notes = [r for r in rows if r.reasons or r.note]
    if notes:
        out.append("")
        for r in notes:
            text = "; ".join(r.reasons) if r.reasons else ""
            if r.note:
                text = (text + ". " if text else "") + r.note
            out.append(f"- **{r.case}** ({r.backend}, {r.verdict}): {text}")
    passed = sum(r.verdict == "PASS" for r in rows)
    out.append("")
    out.append(f"{passed} of {len(rows)} cases PASS; {sum(r.verdict == 'FAIL (known)' for r in rows)} FAIL (known), "
               f"{sum(r.verdict == 'FAIL' for r in rows)} FAIL.")
    return "\n".join(out) + "\n"


def _json_row(r: Row) -> dict[str, Any]:
    d = r.as_dict()
    d["stroke_range_m"] = list(r.stroke_range_m) if r.stroke_range_m else None
    return d


def write(rows: list[Row], out: Path, header: str = "") -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / "faults.md", out / "faults.json"
    md.write_text(markdown(rows, header), encoding="utf-8")
    js.write_text(json.dumps({"rows": [_json_row(r) for r in rows]}, indent=1) + "\n", encoding="utf-8")
    return md, js
