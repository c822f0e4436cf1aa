"""summary.json and the table beside the letter's figures, from a run's time series (offline
records or the recordings of the node graph)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ll_control.core.controllers import CONTROLLERS

from .metrics import lateral_line_metrics, position_metrics

# The letter's results (Sec. IV-B): mean and RMS position error, and the lateral line's error.
LETTER = {
    "controllers": {
        "rise_ll": {"mean_error_m": 0.003, "rms_error_m": 0.013},
        "rise_baseline": {"mean_error_m": 0.044, "rms_error_m": 0.051},
        "pd_ll": {"mean_error_m": 0.243, "rms_error_m": 0.281},
    },
    "lateral_line": {"max_abs_error_N": 0.78, "max_rel_error": 0.052},
}


def summarize(
    records: dict[str, dict[str, np.ndarray]], meta: dict | None = None, durations: dict[str, float] | None = None
) -> dict:
    """The summary of the three runs; the lateral line is judged on the rise_ll run (Fig. 5).
    durations: each run's declared duration [s] (a bag's custom_data), against which the samples
    it holds are counted (`run_coverage`: a cut-short recording says so)."""
    out: dict = {"controllers": {name: position_metrics(rec) for name, rec in records.items()}}
    for name, duration in (durations or {}).items():
        if duration and name in records:
            out["controllers"][name].update(run_coverage_of(records[name]["t"], duration))
    ll_run = "rise_ll" if "rise_ll" in records else next(iter(records))
    out["lateral_line"] = {"run": ll_run, **lateral_line_metrics(records[ll_run])}
    out["letter"] = LETTER
    if meta:
        out["meta"] = meta
    return out


def run_coverage_of(t: np.ndarray, duration: float) -> dict:
    """The share of a run's declared samples (0 .. duration at its own period) that a record holds."""
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.01
    expected = int(round(duration / period)) + 1
    return {"declared_duration_s": float(duration), "run_coverage": min(1.0, len(t) / expected)}


def finite_json(x):
    """The summary with every non-finite number as null: JSON has no NaN (and a reader's parser
    may refuse it). The metrics say why a figure is missing (`reason`)."""
    if isinstance(x, dict):
        return {k: finite_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_json(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_summary(summary: dict, out_dir: Path) -> Path:
    path = Path(out_dir) / "summary.json"
    path.write_text(json.dumps(finite_json(summary), indent=2, sort_keys=True, allow_nan=False) + "\n")
    return path


def _ratio(ours: float | None, letter: float) -> str:
    return f"{ours / letter:5.2f}x" if letter and ours is not None else "   -"


def _f(x: float | None, scale: float = 1.0, fmt: str = ".2f") -> str:
    return "n/a" if x is None else format(x * scale, fmt)


def table(summary: dict) -> str:
    """Markdown table: ours beside the letter's, with the ratio."""
    rows = ["| quantity | letter | ours | ours / letter |", "|---|---|---|---|"]
    names = [n for n in CONTROLLERS if n in summary["controllers"]]
    for name in names + [n for n in summary["controllers"] if n not in names]:
        c = summary["controllers"][name]
        L = LETTER["controllers"].get(name)  # the letter ran three of the registered laws
        for key, what in (("mean_error_m", "mean"), ("rms_error_m", "RMS")):
            theirs = f"{L[key] * 100:.1f}" if L else "-"
            rows.append(
                f"| {name}: {what} position error (cm) | {theirs} | {_f(c[key], 100)} | "
                f"{_ratio(c[key], L[key]) if L else '-'} |"
            )
        rows.append(f"| {name}: signed mean x error (cm) | - | {_f(c['signed_mean_x_error_m'], 100)} | - |")
        if c.get("run_coverage", 1.0) < 1.0:
            rows.append(
                f"| {name}: run recorded (% of its declared {c['declared_duration_s']:g} s) | - | "
                f"{_f(c['run_coverage'], 100, '.1f')} | - |"
            )
        if c.get("coverage", 1.0) < 1.0:
            rows.append(f"| {name}: samples with pose and reference (%) | - | {_f(c['coverage'], 100, '.1f')} | - |")
    ll = summary["lateral_line"]
    L = LETTER["lateral_line"]
    rows.append(
        f"| lateral line: max sway force error (N) | {L['max_abs_error_N']:.2f} | "
        f"{_f(ll['max_abs_error_N'], 1, '.3f')} | {_ratio(ll['max_abs_error_N'], L['max_abs_error_N'])} |"
    )
    rows.append(
        f"| lateral line: max error / peak force (%) | {L['max_rel_error'] * 100:.1f} | "
        f"{_f(ll['max_rel_error'], 100)} | {_ratio(ll['max_rel_error'], L['max_rel_error'])} |"
    )
    rows.append(
        f"| lateral line: peak sway force (N) | ~15 (0.78 N / 5.2 %) | {_f(ll['peak_force_N'], 1, '.1f')} | - |"
    )
    if ll.get("coverage", 1.0) < 1.0:
        rows.append(f"| lateral line: samples with both wrenches (%) | - | {_f(ll['coverage'], 100, '.1f')} | - |")
    return "\n".join(rows)


def hil_table(summary: dict, tolerance: float = 0.25) -> str:
    """Markdown: each controller's RMS position error in HIL beside its lockstep figure (within
    `tolerance` of it?), the order of the controllers by RMS in both, and the loop's figures."""
    lock, hil, info = summary["lockstep"], summary["controllers"], summary["meta"]["hil"]
    rows = [
        "| controller | lockstep RMS (cm) | HIL RMS (cm) | HIL / lockstep | within 25 % | command latency "
        "median / p99 / max (ms) | deadline misses | bag: odom, clouds, not received |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in hil:
        a, b, i = lock[name]["rms_error_m"], hil[name]["rms_error_m"], info[name]
        ok = a is not None and b is not None and abs(b / a - 1.0) <= tolerance
        rows.append(
            f"| {name} | {_f(a, 100)} | {_f(b, 100)} | {_ratio(b, a)} | {'yes' if ok else 'no'} | "
            f"{i.get('latency_median_ms', '-')} / {i.get('latency_p99_ms', '-')} / {i.get('latency_max_ms', '-')} | "
            f"{i['deadline_misses']} of {i['samples']} | {i['odom_recorded']}/{i['odom_published']}, "
            f"{i['clouds_recorded']}/{i['frames_sent']}, {i['not_received_by_recorder']} |"
        )
    order = lambda d: [n for n, _ in sorted(((n, d[n]["rms_error_m"]) for n in hil), key=lambda x: x[1])]
    same = order(lock) == order(hil)
    rows.append("")
    rows.append(
        f"Order by RMS: lockstep {' < '.join(order(lock))}; HIL {' < '.join(order(hil))} "
        f"({'kept' if same else 'NOT kept'})."
    )
    return "\n".join(rows)


def within_factor(summary: dict, factor: float = 2.0) -> dict[str, bool]:
    """For each reported figure: is ours within `factor` of the letter's?"""
    res = {}
    for name, L in LETTER["controllers"].items():
        if name in summary["controllers"]:
            for k, v in L.items():
                ours = summary["controllers"][name][k]
                res[f"{name}.{k}"] = ours is not None and v / factor <= ours <= v * factor
    for k, v in LETTER["lateral_line"].items():
        ours = summary["lateral_line"][k]
        res[f"lateral_line.{k}"] = ours is not None and v / factor <= ours <= v * factor
    return res
