"""Writing an experiment's results: traces CSV, summary.json, a Markdown table, PNG figures.

Degrees only here, at the edge: tables and figures show mm and degrees; summary.json keeps SI
(m, rad) with the unit in each key.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from rtctl.trajectory import AXES

from . import metrics as mt
from .runner import Trace
from .suite import SINES, STEP_AMPLITUDES, ExperimentResult

__all__ = ["write_all", "write_traces", "write_summary", "markdown_table", "plot_experiment", "PAPER"]

# The paper's numbers (section 4), for the tables.
PAPER = {
    "step": {"pdgc": {"heave_m": 0.1e-3, "yaw_rad": math.radians(0.03), "max_linear_m": 0.41e-3,
                      "max_angular_rad": math.radians(0.04)},
             "pid": {"heave_m": 1.01e-3, "yaw_rad": math.radians(0.052), "max_linear_m": 1.01e-3,
                     "max_angular_rad": math.radians(0.052)}},
    "robustness": {"pdgc": {"nominal_db_linear": 0.661, "nominal_db_angular": 0.153, "loaded_db_linear": 0.644,
                            "loaded_db_angular": 0.154, "phase_linear_rad": 0.14, "phase_angular_rad": 0.023}},
}

_COLOURS = {"pdgc": "tab:blue", "pid": "tab:red", "pdgc_id": "tab:green", "pdgc_payload": "tab:purple",
            "pdgc_id_payload": "tab:orange", "pdgc_friction": "tab:brown", "pdgc_ff": "tab:olive", "default": "tab:gray"}


def _scale(axis: int) -> tuple[float, str]:
    """Display factor and unit: mm for linear axes, degrees for angular ones."""
    return (1e3, "mm") if axis < 3 else (180.0 / math.pi, "°")


def write_traces(result: ExperimentResult, path: Path, every: int = 2) -> Path:
    """All traces in one CSV (every ``every``-th cycle): run, controller, t, reference, pose, currents."""
    cols = ["run", "controller", "t_s"] + [f"ref_{a}" for a in AXES] + [f"pose_{a}" for a in AXES] + \
        [f"current_{i}_ma" for i in range(6)]
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["# pose and reference in m and rad (SI); currents in mA"])
        w.writerow(cols)
        for tr in result.traces:
            for k in range(0, tr.times_s.size, every):
                w.writerow([tr.name, tr.variant, f"{tr.times_s[k]:.4f}"]
                           + [f"{x:.9g}" for x in tr.reference[k]] + [f"{x:.9g}" for x in tr.pose[k]]
                           + [f"{x:.5g}" for x in tr.currents_ma[k]])
    return path


def write_summary(result: ExperimentResult, path: Path) -> Path:
    path.write_text(json.dumps(result.summary, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    return path


def _fmt(v: float | None, axis: int, digits: int = 4) -> str:
    if v is None:
        return "—"
    k, _ = _scale(axis)
    return f"{v * k:.{digits}f}"


def markdown_table(result: ExperimentResult) -> str:
    """The result as the paper reports it: one row per DOF, one column group per controller."""
    s = result.summary
    variants = list(s.get("controllers", {}))   # decompose has cases, not controllers
    keys = mt.axis_keys()
    lines = [f"### `rtctl sim {result.name}` (seed {s['seed']})", ""]
    if result.name == "step":
        head = ["DOF", "step"] + [f"{v}: steady-state error" for v in variants] + ["paper PDGC", "paper PID"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for d, key in enumerate(keys):
            k, unit = _scale(d)
            paper = PAPER["step"]
            pp = paper["pdgc"].get(key, paper["pdgc"]["max_linear_m" if d < 3 else "max_angular_rad"])
            pi = paper["pid"].get(key, paper["pid"]["max_linear_m" if d < 3 else "max_angular_rad"])
            tag = "" if key in paper["pdgc"] else " (max)"
            row = [AXES[d], f"{STEP_AMPLITUDES[d] * k:g} {unit}"]
            row += [f"{_fmt(s['controllers'][v]['steady_state_error'][key], d)} {unit}" for v in variants]
            row += [f"{pp * k:.3g} {unit}{tag}", f"{pi * k:.3g} {unit}{tag}"]
            lines.append("| " + " | ".join(row) + " |")
        lines += ["", "Steady-state error: mean |true pose − reference| over 2–3 s after the step starts."]
    elif result.name in ("sine", "robustness"):
        head = ["DOF", "sine"]
        if result.name == "sine":
            for v in variants:
                head += [f"{v}: amplitude dB", f"{v}: phase delay rad", f"{v}: rms error"]
        else:
            for v in variants:
                head += [f"{v}: Δ dB at {s['controllers'][v]['robustness']['payload_factor']:.0%}",
                         f"{v}: Δ phase rad", f"{v}: steady-state error at {s['controllers'][v]['robustness']['payload_factor']:.0%}"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for d, key in enumerate(keys):
            k, unit = _scale(d)
            amp, f = SINES[d]
            row = [AXES[d], f"{amp * k:g} {unit} at {f:g} Hz"]
            if result.name == "sine":
                for v in variants:
                    t = s["controllers"][v]["tracking"]
                    row += [_num(t["amplitude_db"][key], 3), _num(t["phase_rad"][key], 3),
                            f"{_fmt(t['rms'][key], d)} {unit}"]
            else:
                for v in variants:
                    r = s["controllers"][v]["robustness"]
                    row += [_num(r["amplitude_change_db"][key], 3), _num(r["phase_change_rad"][key], 3),
                            f"{_fmt(s['controllers'][v]['steady_state_error'][key], d)} {unit}"]
            lines.append("| " + " | ".join(row) + " |")
        lines += ["", "Amplitude: 20·log10(response/reference) at the sine frequency (negative: fading); "
                  "phase delay positive when the response lags; both from a least-squares fit over the "
                  "last whole cycles. rms error: true pose − reference on the excited DOF. Δ: loaded minus "
                  "nominal payload (the controllers keep the nominal model)."]
        if result.name == "robustness":
            p = PAPER["robustness"]["pdgc"]
            lines.append(f"Paper (PDGC, +12 % payload): amplitude fading {p['loaded_db_linear']} dB linear, "
                         f"{p['loaded_db_angular']} dB angular (nominal {p['nominal_db_linear']}, "
                         f"{p['nominal_db_angular']}); extra phase delay {p['phase_linear_rad']} rad linear, "
                         f"{p['phase_angular_rad']} rad angular.")
    elif result.name == "decompose":
        lines += ["| case | controller | 2 Hz sway dB | 2 Hz sway phase rad | motion rms mm | motion max mm | "
                  "motion rms ° | motion max ° |", "|---|---|---|---|---|---|---|---|"]
        for name, c in s["cases"].items():
            lines.append(f"| {name} | {c['variant']} | {c['sway_2hz_db']:+.3f} | {c['sway_2hz_phase_rad']:+.4f} | "
                         f"{c['motion_rms_m'] * 1e3:.3f} | {c['motion_max_m'] * 1e3:.3f} | "
                         f"{math.degrees(c['motion_rms_rad']):.4f} | {math.degrees(c['motion_max_rad']):.4f} |")
        faults = [f"{n}: {', '.join(c['faults'])}" for n, c in s["cases"].items() if c["faults"]]
        lines += ["", "Faults: " + ("; ".join(faults) if faults else "none")]
        lines += [f"Note: {n}" for n in s["notes"]]
        return "\n".join(lines) + "\n"
    elif result.name == "sweep":
        freqs = s["frequencies_hz"]
        for v in variants:
            lines += [f"{v}: amplitude dB / phase delay rad of the true pose, sines of half the paper's amplitude",
                      "", "| DOF | " + " | ".join(f"{f:g} Hz" for f in freqs) + " | peak dB |",
                      "|" + "---|" * (len(freqs) + 2)]
            for key, r in s["controllers"][v]["sweep"].items():
                cells = [f"{a:+.2f} / {p:.3f}" for a, p in zip(r["amplitude_db"], r["phase_rad"])]
                lines.append(f"| {key.rsplit('_', 1)[0]} | " + " | ".join(cells) + f" | {r['peak_db']:+.2f} |")
            lines.append("")
    else:
        head = ["DOF"] + [f"{v}: rms error" for v in variants] + [f"{v}: max error" for v in variants]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for d, key in enumerate(keys):
            _, unit = _scale(d)
            row = [AXES[d]] + [f"{_fmt(s['controllers'][v]['tracking']['rms'][key], d)} {unit}" for v in variants]
            row += [f"{_fmt(s['controllers'][v]['tracking']['max'][key], d)} {unit}" for v in variants]
            lines.append("| " + " | ".join(row) + " |")
    faults = {v: s["controllers"][v]["faults"] for v in variants}
    lines += ["", "Faults: " + ("none" if not any(faults.values()) else
                                "; ".join(f"{v}: {', '.join(f)}" for v, f in faults.items() if f))]
    lines += [f"Note: {n}" for n in s["notes"]]
    return "\n".join(lines) + "\n"


def _num(v: float | None, digits: int) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def plot_experiment(result: ExperimentResult, path: Path, *, error: bool = False, runs_prefix: str | None = None) -> Path:
    """Six panels, one per DOF run: response (or error) against time, controllers overlaid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(11, 5.5), sharex=False)
    by_dof: dict[int, list[Trace]] = {}
    for tr in result.traces:
        if runs_prefix is None or tr.name.startswith(runs_prefix):
            d = next((i for i, a in enumerate(AXES) if tr.name.endswith(a)), 0)
            by_dof.setdefault(d, []).append(tr)
    if result.name == "trajectory":  # one run per controller, every DOF moving
        by_dof = {d: list(result.traces) for d in range(6)}
    for ax, (d, traces) in zip(axes.flat, sorted(by_dof.items())):
        k, unit = _scale(d)
        if not error:
            ax.plot(traces[0].times_s, traces[0].reference[:, d] * k, "k--", lw=1.0, label="reference")
        for tr in traces:
            y = tr.error[:, d] if error else tr.pose[:, d]
            pct = [w for w in tr.name.split() if w.endswith("%")]
            style = ":" if pct and pct[0] != "100%" else "-"
            ax.plot(tr.times_s, y * k, style, lw=0.9, color=_COLOURS.get(tr.variant),
                    label=" ".join([tr.variant] + pct))
        ax.set_title(AXES[d] if result.name != "trajectory" else traces[0].name, fontsize=9)
        ax.set_ylabel(f"{'error' if error else AXES[d]} ({unit})", fontsize=8)
        ax.tick_params(labelsize=7)
        if error and result.name == "step":
            ax.set_xlim(traces[0].times_s[0] + 1.0, traces[0].times_s[-1])
            lim = max(np.nanmax(np.abs(tr.error[tr.times_s > 1.5, d])) for tr in traces) * k
            ax.set_ylim(-1.1 * lim, 1.1 * lim)
    axes.flat[0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)", fontsize=8)
    fig.suptitle(f"rtctl sim {result.name}: {'error' if error else 'response'} (true pose), seed {result.summary['seed']}",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)
    return path


def plot_sweep(result: ExperimentResult, path: Path) -> Path:
    """The frequency response of every DOF: amplitude (dB) and phase delay (rad) against frequency."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = result.summary
    fig, (a_db, a_ph) = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
    for v, res in s["controllers"].items():
        for d, (key, r) in enumerate(res["sweep"].items()):
            label = key.rsplit("_", 1)[0] + ("" if len(s["controllers"]) == 1 else f" ({v})")
            a_db.plot(s["frequencies_hz"], r["amplitude_db"], "o-", ms=3, lw=1.0, label=label)
            a_ph.plot(s["frequencies_hz"], r["phase_rad"], "o-", ms=3, lw=1.0, label=label)
    a_db.axhline(1.0, color="k", ls=":", lw=0.8)
    a_db.axhline(0.0, color="k", lw=0.5)
    a_db.set_ylabel("amplitude (dB)")
    a_ph.set_ylabel("phase delay (rad)")
    a_ph.set_xlabel("frequency (Hz)")
    a_db.legend(fontsize=7, ncol=3)
    a_db.set_title(f"rtctl sim sweep: frequency response of each DOF (true pose), seed {s['seed']}", fontsize=10)
    for ax in (a_db, a_ph):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def write_all(result: ExperimentResult, out_dir: Path) -> list[Path]:
    """traces.csv, summary.json, table.md and the figures into ``out_dir``; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [write_traces(result, out_dir / "traces.csv"), write_summary(result, out_dir / "summary.json")]
    table = out_dir / "table.md"
    table.write_text(markdown_table(result), encoding="utf-8")
    paths.append(table)
    if result.name == "sweep":
        return paths + [plot_sweep(result, out_dir / "sweep_response.png")]
    if result.name in ("motion", "decompose"):  # many runs, each moving every DOF: the table says it
        return paths
    prefix = {"robustness": "sine"}.get(result.name)
    paths.append(plot_experiment(result, out_dir / f"{result.name}_response.png", runs_prefix=prefix))
    paths.append(plot_experiment(result, out_dir / f"{result.name}_error.png", error=True, runs_prefix=prefix))
    return paths
