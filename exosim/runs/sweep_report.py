"""A sweep's summary: the metabolic proxy's changes between conditions, beside the study's, and
three plots.

`summary.md` holds the changes of the person's metabolic proxy (`metabolic_proxy_w_per_kg`, the
positive mechanical power of the sagittal hips, knees and ankles, `exosim.metabolics`), per speed
and over the sweep: assist-on vs assist-off, assist-on vs no-exo and assist-off vs no-exo. Each
change is 100 (a / b - 1) % per person and speed, then averaged (over people per speed; over
people and speeds overall); only cells with status "ok" count. The plots:

- `proxy_vs_speed.png`: the proxy against speed per condition (mean ± SD over people);
- `rmse_vs_speed.png`: the assist-on controller's hip moment estimation RMSE against speed;
- `assist_cycle.png`: the mean assistance torque over the gait cycle at a few speeds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exosim.files import write_figure_atomic, write_text_atomic
from exosim.runs.cells import CYCLE_BINS
from exosim.runs.sweep import SweepOutcome
from exosim.sim import CONDITIONS

STUDY_CHANGES_PCT = {("assist-on", "assist-off"): -20.5, ("assist-on", "no-exo"): -10.5,
                     ("assist-off", "no-exo"): 12.5}
"""The study's metabolic changes in people, %: powered vs unpowered exo, powered exo vs none, and
wearing it unpowered vs none."""
COMPARISON_NAMES = {("assist-on", "assist-off"): "assist-on vs assist-off",
                    ("assist-on", "no-exo"): "assist-on vs no-exo",
                    ("assist-off", "no-exo"): "assist-off vs no-exo (wearing it unpowered)"}
CYCLE_PLOT_SPEEDS_M_S = (0.75, 1.25, 1.75)
"""The assistance torque is plotted at the sweep's speeds nearest these, m/s."""
SUMMARY_FILE = "summary.md"
PLOT_FILES = ("proxy_vs_speed.png", "rmse_vs_speed.png", "assist_cycle.png")
_PROXY = "metabolic_proxy_w_per_kg"
_RMSE = "moment_rmse_nm_per_kg"


@dataclass(frozen=True, eq=False)
class SweepArrays:
    """A sweep's results on a grid: axis 0 people, 1 speeds, 2 conditions (`CONDITIONS` order);
    NaN where a cell is missing or not ok.

    Attributes:
        speeds_m_s: (S,) m/s.
        proxy_w_per_kg: (P, S, 3) metabolic proxy, W/kg.
        rmse_nm_per_kg: (P, S) assist-on hip moment estimation RMSE, Nm/kg.
        assist_cycle_nm: (P, S, CYCLE_BINS) assist-on mean torque over the gait cycle, Nm.
    """

    speeds_m_s: np.ndarray
    proxy_w_per_kg: np.ndarray
    rmse_nm_per_kg: np.ndarray
    assist_cycle_nm: np.ndarray

    def change_pct(self, condition: str, baseline: str) -> np.ndarray:
        """(P, S) change of the proxy from `baseline` to `condition`, %."""
        a, b = (self.proxy_w_per_kg[:, :, CONDITIONS.index(c)] for c in (condition, baseline))
        return 100.0 * (a / b - 1.0)

    def overall_changes_pct(self) -> dict[tuple[str, str], float]:
        """Each of `COMPARISON_NAMES`' changes averaged over people and speeds, %; NaN where
        no person and speed has both conditions."""
        return {pair: float(_mean(self.change_pct(*pair))) for pair in COMPARISON_NAMES}


def sweep_arrays(outcome: SweepOutcome) -> SweepArrays:
    """The grid of `outcome`'s results."""
    config = outcome.config
    people = {s.label: i for i, s in enumerate(config.subjects)}
    speeds = {v: j for j, v in enumerate(config.speeds_m_s)}
    shape = (len(people), len(speeds))
    proxy, rmse = np.full((*shape, len(CONDITIONS)), np.nan), np.full(shape, np.nan)
    cycle = np.full((*shape, CYCLE_BINS), np.nan)
    for cell, result in outcome.results.items():
        if result.status != "ok":
            continue
        i, j = people[cell.subject.label], speeds[cell.speed_m_s]
        k = CONDITIONS.index(cell.condition)
        proxy[i, j, k] = result.metrics[_PROXY]
        if cell.condition == "assist-on":
            rmse[i, j], cycle[i, j] = result.metrics[_RMSE], result.assist_cycle_nm
    return SweepArrays(np.array(config.speeds_m_s), proxy, rmse, cycle)


def _mean(values: np.ndarray, axis: int | None = None) -> np.ndarray:
    """NaN-ignoring mean; NaN (without a warning) where nothing is finite."""
    finite = np.isfinite(values)
    total = np.where(finite, values, 0.0).sum(axis=axis)
    count = finite.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _fmt(value: float, digits: int = 3, signed: bool = False) -> str:
    if not np.isfinite(value):
        return "–"
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


def summary_markdown(outcome: SweepOutcome, arrays: SweepArrays) -> str:
    """The text of `summary.md`."""
    config = outcome.config
    statuses = [r.status for r in outcome.results.values()]
    counts = ", ".join(f"{statuses.count(s)} {s}" for s in ("ok", "failed", "error"))
    speeds = arrays.speeds_m_s
    people = ", ".join(s.label for s in config.subjects[:5]) + (
        ", ..." if len(config.subjects) > 5 else "")
    lines = [
        "# Sweep summary", "",
        f"Controller `{config.controller}`; {len(config.subjects)} person(s) ({people}); "
        f"{len(speeds)} speed(s), {speeds.min():.2f}–{speeds.max():.2f} m/s; conditions "
        f"{', '.join(config.conditions)}; {config.seconds:g} s per cell. Cells: "
        f"{len(outcome.results)} of {len(config.cells)} done ({counts}).", "",
        "Metabolic proxy: the person's positive mechanical power of the sagittal hips, knees "
        "and ankles, W/kg (`exosim.metabolics`), with the exo torque taken off the person's hip "
        "torque. A change is 100 (a / b − 1) % per person and speed, averaged.", "",
        "| change of the metabolic proxy | exosim, all speeds | study, people |",
        "|---|---|---|"]
    for pair, change in arrays.overall_changes_pct().items():
        lines.append(f"| {COMPARISON_NAMES[pair]} | {_fmt(change, 1, True)} % | "
                     f"{STUDY_CHANGES_PCT[pair]:+.1f} % |")
    lines += ["", "## Per speed (means over people)", "",
              "| speed, m/s | " + " | ".join(f"{c}, W/kg" for c in CONDITIONS)
              + " | on vs off, % | on vs no-exo, % | off vs no-exo, % "
                "| estimation RMSE, Nm/kg |",
              "|" + "---|" * (len(CONDITIONS) + 5)]
    proxy = _mean(arrays.proxy_w_per_kg, axis=0)  # (S, 3)
    changes = [_mean(arrays.change_pct(*pair), axis=0) for pair in COMPARISON_NAMES]
    rmse = _mean(arrays.rmse_nm_per_kg, axis=0)
    for j, speed in enumerate(speeds):
        cells = [_fmt(v) for v in proxy[j]] + [_fmt(c[j], 1, True) for c in changes]
        lines.append(f"| {speed:.2f} | " + " | ".join(cells) + f" | {_fmt(rmse[j])} |")
    bad = [(cell, r) for cell, r in outcome.results.items() if r.status != "ok"]
    if bad:
        lines += ["", "## Cells that did not finish ok", "", "| cell | status | error |",
                  "|---|---|---|"]
        lines += [f"| {cell.label} | {r.status} | {r.error.replace('|', '/')} |"
                  for cell, r in bad]
    lines += ["", "## Plots", ""] + [f"![{name[:-4]}]({name})" for name in PLOT_FILES]
    return "\n".join(lines) + "\n"


def _band(ax, x: np.ndarray, values: np.ndarray, label: str) -> None:
    """Mean over axis 0 with a ±SD band (where more than one person has a value)."""
    mean = _mean(values, axis=0)
    (line,) = ax.plot(x, mean, marker="o", markersize=3, label=label)
    if len(values) > 1:
        finite = np.isfinite(values)
        spread = np.sqrt(_mean((values - mean) ** 2, axis=0) * finite.sum(0)
                         / np.maximum(finite.sum(0) - 1, 1))
        ax.fill_between(x, mean - spread, mean + spread, color=line.get_color(), alpha=0.2)


def _cycle_speeds(speeds: np.ndarray) -> list[int]:
    """Indices of the sweep speeds nearest `CYCLE_PLOT_SPEEDS_M_S`, each once, in order."""
    return sorted({int(np.argmin(np.abs(speeds - v))) for v in CYCLE_PLOT_SPEEDS_M_S})


def write_plots(outcome: SweepOutcome, arrays: SweepArrays) -> None:
    """The three plots of the module docstring, into the sweep's folder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    speeds = arrays.speeds_m_s
    figure, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    for k, condition in enumerate(CONDITIONS):
        if condition in outcome.config.conditions:
            _band(ax, speeds, arrays.proxy_w_per_kg[:, :, k], condition)
    ax.set(xlabel="belt speed, m/s", ylabel="metabolic proxy, W/kg",
           title="Person's positive joint power")
    ax.legend()
    write_figure_atomic(outcome.folder / PLOT_FILES[0], figure)
    plt.close(figure)

    figure, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    _band(ax, speeds, arrays.rmse_nm_per_kg, outcome.config.controller)
    ax.set(xlabel="belt speed, m/s", ylabel="hip moment RMSE, Nm/kg",
           title="Estimation error (assist-on)", ylim=(0, None))
    ax.legend()
    write_figure_atomic(outcome.folder / PLOT_FILES[1], figure)
    plt.close(figure)

    figure, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    cycle_pct = (np.arange(CYCLE_BINS) + 0.5) * 100.0 / CYCLE_BINS
    for j in _cycle_speeds(speeds):
        _band(ax, cycle_pct, arrays.assist_cycle_nm[:, j], f"{speeds[j]:.2f} m/s")
    ax.axhline(0.0, color="0.5", linewidth=0.8)
    ax.set(xlabel="gait cycle, % (heel strike at 0)", ylabel="exo torque, Nm (+ flexion)",
           title=f"Assistance over the gait cycle ({outcome.config.controller})")
    ax.legend()
    write_figure_atomic(outcome.folder / PLOT_FILES[2], figure)
    plt.close(figure)


def write_report(outcome: SweepOutcome) -> None:
    """`summary.md` and the plots, into the sweep's folder."""
    arrays = sweep_arrays(outcome)
    write_plots(outcome, arrays)
    write_text_atomic(outcome.folder / SUMMARY_FILE, summary_markdown(outcome, arrays))
