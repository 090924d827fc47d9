"""An assistance search's report: `search.csv`, `summary.md` and a heat map per speed.

`search.csv` has one row per run (the assist-off runs, then every assist-on point with its
change vs the assist-off run at its speed, `Point.change_pct`: negative is a saving);
`summary.md` per controller and speed the best point beside the reference point;
`heatmap_<speed>.png` the change over the (gain, delay) grid, a panel per controller, with the
best point (star), the reference point (circle) and refined points (dots, in the same colours).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from exosim.files import write_figure_atomic, write_text_atomic
from exosim.runs.cells import NO_CONTROLLER, CellResult
from exosim.runs.search import PROXY, SPACES, Point, SearchOutcome
from exosim.sim import SimConfig

TABLE_FILE = "search.csv"
SUMMARY_FILE = "summary.md"
_SHOWN_METRICS = ("hip_positive_work_j_per_kg_per_stride", "hip_positive_power_w_per_kg",
                  "peak_assist_stance_nm", "peak_assist_swing_nm", "exo_positive_power_w",
                  "exo_net_power_w", "moment_rmse_nm_per_kg", "tracking_rms_deg",
                  "support_force_rms_bw")
"""Metrics copied into `search.csv` besides the proxy."""


def table_columns() -> tuple[str, ...]:
    """The columns of `search.csv`, units in the names."""
    return ("controller", "condition", "speed_m_s", "gain_k", "kappa_nm", "delay_s", "stage",
            PROXY, "assist_off_proxy_w_per_kg", "change_w_per_kg", "change_pct",
            *_SHOWN_METRICS, "status", "error", "wall_s")


def _row(controller: str, condition: str, speed: float, result: CellResult,
         point: Point | None = None) -> dict[str, Any]:
    row = dict.fromkeys(table_columns(), math.nan) | {
        "controller": controller, "condition": condition, "speed_m_s": speed,
        "stage": "" if point is None else point.stage, "status": result.status,
        "error": result.error, "wall_s": result.wall_s,
        **{k: result.metrics.get(k, math.nan) for k in (PROXY, *_SHOWN_METRICS)}}
    if point is not None:
        row[SPACES[controller].gain_param] = point.gain
        row |= {"delay_s": point.delay_s, "assist_off_proxy_w_per_kg": point.off_proxy_w_per_kg,
                "change_w_per_kg": point.change_w_per_kg,
                "change_pct": point.change_pct}
    return row


def _csv_text(rows: Iterable[dict[str, Any]]) -> str:
    def cell(value: Any) -> str:
        if isinstance(value, float):
            return f"{value:.9g}" if math.isfinite(value) else ""
        return str(value)

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(table_columns())
    writer.writerows([cell(row[name]) for name in table_columns()] for row in rows)
    return buffer.getvalue()


def _write_table(outcome: SearchOutcome) -> None:
    rows = [_row(NO_CONTROLLER, "assist-off", speed, result)
            for speed, result in outcome.off.items()]
    rows += [_row(p.controller, "assist-on", p.speed_m_s, p.result, p) for p in outcome.points]
    write_text_atomic(outcome.folder / TABLE_FILE, _csv_text(rows))


def _fmt(value: float, digits: int = 1, signed: bool = True) -> str:
    if not math.isfinite(value):
        return "–"
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


def summary_markdown(outcome: SearchOutcome) -> str:
    """The text of `summary.md`."""
    config = outcome.config
    lines = [
        "# Assistance search", "",
        f"Person {config.subject.label}; {config.seconds:g} s per run (the first "
        f"{SimConfig.settle_s:g} s left out), seed {config.seed}; {config.refine} refinement "
        f"round(s). Reduction: 100 (1 − on / off) % of the person's metabolic proxy "
        f"(`{PROXY}`: positive joint power of the sagittal hips, knees and ankles) vs "
        f"assist-off at the same speed. The study found its delay (0.3 s) by trial on people; "
        f"this search finds the best one in simulation, where the person takes the exo's "
        f"torque off their own at once and keeps their gait (`exosim.sim`).", ""]
    for controller in config.controllers:
        space = SPACES[controller]
        gains, delays = config.grid(controller)
        reference = space.describe(*space.reference)
        lines += [
            f"## {controller}", "",
            f"Grid: {space.gain_name} {gains[0]:g}–{gains[-1]:g} ({len(gains)} values), "
            f"{space.delay_name} {delays[0]:g}–{delays[-1]:g} s ({len(delays)} values).", "",
            f"| speed, m/s | assist-off, W/kg | best {space.gain_label} | best "
            f"{space.delay_label} | change at best, % | at {space.reference_name} "
            f"({reference}), % | peak assist stance / swing at best, Nm |",
            "|---|---|---|---|---|---|---|"]
        for speed in config.speeds_m_s:
            best, ref = outcome.best(controller, speed), outcome.reference(controller, speed)
            off = outcome.off[speed].metrics[PROXY] if outcome.off[speed].status == "ok" \
                else math.nan
            if best is None:
                lines.append(f"| {speed:.2f} | {_fmt(off, 3, False)} | – | – | – | – | – |")
                continue
            metrics = best.result.metrics
            lines.append(
                f"| {speed:.2f} | {_fmt(off, 3, False)} | {best.gain:g} | {best.delay_s:g} | "
                f"{_fmt(best.change_pct)} | {_fmt(ref.change_pct)} | "
                f"{_fmt(metrics['peak_assist_stance_nm'], 2, False)} / "
                f"{_fmt(metrics['peak_assist_swing_nm'], 2, False)} |")
        lines.append("")
    bad = [(f"{p.controller}, {SPACES[p.controller].describe(p.gain, p.delay_s)}", p.speed_m_s,
            p.result) for p in outcome.points if p.result.status != "ok"]
    bad += [("assist-off", s, r) for s, r in outcome.off.items() if r.status != "ok"]
    if bad:
        lines += ["## Runs that did not finish ok", "", "| run | speed, m/s | status | error |",
                  "|---|---|---|---|"]
        lines += [f"| {run} | {s:.2f} | {r.status} | {r.error.replace('|', '/')} |"
                  for run, s, r in bad]
        lines.append("")
    lines += ["## Heat maps", ""] + [f"![{speed:.2f} m/s]({heatmap_file(speed)})"
                                     for speed in config.speeds_m_s]
    return "\n".join(lines) + "\n"


def heatmap_file(speed_m_s: float) -> str:
    """The heat map's file name at `speed_m_s`, e.g. `heatmap_1.25.png`."""
    return f"heatmap_{speed_m_s:.2f}.png"


def _edges(values: tuple[float, ...]) -> np.ndarray:
    """Cell edges around sorted `values` (midpoints; half a spacing beyond the ends)."""
    v = np.asarray(values, dtype=float)
    if len(v) == 1:
        half = 0.05 * (abs(v[0]) or 1.0)
        return np.array([v[0] - half, v[0] + half])
    middle = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - middle[0]], middle, [2 * v[-1] - middle[-1]]])


def write_heatmap(outcome: SearchOutcome, speed_m_s: float) -> Path:
    """`heatmap_<speed>.png`: the change over (gain, delay) per controller, with the best
    (star) and the reference (circle) points; refined points are dots in the same colours."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize

    config = outcome.config
    changes = [p.change_pct for c in config.controllers for p in outcome.at(c, speed_m_s)]
    limit = max([abs(r) for r in changes if math.isfinite(r)], default=1.0) or 1.0
    norm = Normalize(-limit, limit)  # white at 0: blue (negative) saves, red costs the person
    n = len(config.controllers)
    figure, axes = plt.subplots(1, n, figsize=(4.8 * n + 1.0, 4.6), layout="constrained",
                                squeeze=False)
    for ax, controller in zip(axes[0], config.controllers, strict=True):
        space = SPACES[controller]
        gains, delays = config.grid(controller)
        points = outcome.at(controller, speed_m_s)
        on_grid = {(p.gain, p.delay_s): p.change_pct for p in points}
        image = np.array([[on_grid.get((g, d), math.nan) for d in delays] for g in gains])
        mesh = ax.pcolormesh(_edges(delays), _edges(gains), image, cmap="RdBu_r", norm=norm)
        for i, g in enumerate(gains):
            for j, d in enumerate(delays):
                if math.isfinite(image[i, j]):
                    ax.text(d, g, f"{image[i, j]:.1f}", ha="center", va="center", fontsize=7)
        extra = [p for p in points if p.stage != "grid" and math.isfinite(p.change_pct)]
        if extra:
            ax.scatter([p.delay_s for p in extra], [p.gain for p in extra],
                       c=[p.change_pct for p in extra], cmap="RdBu_r", norm=norm, s=22,
                       edgecolors="0.3", linewidths=0.5, label="refined")
        reference = outcome.reference(controller, speed_m_s)
        ax.scatter([reference.delay_s], [reference.gain], s=130, facecolors="none",
                   edgecolors="k", linewidths=1.5,
                   label=f"{space.reference_name} ({_fmt(reference.change_pct)} %)")
        best = outcome.best(controller, speed_m_s)
        if best is not None:
            ax.scatter([best.delay_s], [best.gain], marker="*", s=200, c="gold",
                       edgecolors="k", linewidths=0.8,
                       label=f"best ({_fmt(best.change_pct)} %)")
        ax.set(xlabel=space.delay_label, ylabel=space.gain_label,
               title=f"{controller} at {speed_m_s:.2f} m/s")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, fontsize=7,
                  frameon=False)
    figure.colorbar(mesh, ax=axes[0].tolist(),
                    label="metabolic proxy change vs assist-off, % (negative: saves)")
    path = outcome.folder / heatmap_file(speed_m_s)
    write_figure_atomic(path, figure)
    plt.close(figure)
    return path


def write_report(outcome: SearchOutcome) -> None:
    """`search.csv`, `summary.md` and the heat maps, into the search's folder."""
    _write_table(outcome)
    write_text_atomic(outcome.folder / SUMMARY_FILE, summary_markdown(outcome))
    for speed in outcome.config.speeds_m_s:
        write_heatmap(outcome, speed)
