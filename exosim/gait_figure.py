"""The gait-cycle figure: simulated left-leg curves (mean ± SD over strides) on normative bands.

Panels: hip, knee and ankle angles (deg); their internal moments (Nm/kg, + flexion /
dorsiflexion); vertical GRF (BW); hip and ankle power (W/kg, + generation). x: 0-100 % of the
left leg's cycle, heel strike to heel strike; a dotted line marks the mean toe off.
Bands (mean ± 1 SD, `exosim.reference.normative_bands`): adults, Bovi 2011 for angles (the
speed class nearest the run's dimensionless speed) and Winter's natural cadence for kinetics;
children, Schwartz 2008 (nearest speed group), lighter, for kinetics; each source in its own
colour. The simulated SD band is drawn where strides differ; the legend says when it is too
narrow to see (the reference gait repeats one cycle per speed). The run's v* uses
leg length = `reference.LEG_LENGTH_OVER_HEIGHT` × height, as the bands' speeds do.
Drawn on a bare `matplotlib.figure.Figure` (Agg, no pyplot state).
"""

from __future__ import annotations

import os

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from exosim import reference
from exosim.dynamics import IDResult
from exosim.files import write_figure_atomic
from exosim.gait_tables import gait_columns
from exosim.strides import DEFAULT_POINTS, mean_sd, normalise, stride_windows
from exosim.trajectory import Trajectory

# (title, unit, normative variable, CSV column, factor from the column's unit to the shown one)
_PANELS = (
    ("Hip flexion", "deg", "hip_flexion", "hip_flexion_l_rad", np.degrees(1.0)),
    ("Knee flexion", "deg", "knee_flexion", "knee_flexion_l_rad", np.degrees(1.0)),
    ("Ankle dorsiflexion", "deg", "ankle_dorsiflexion", "ankle_dorsiflexion_l_rad",
     np.degrees(1.0)),
    ("Hip flexion moment", "Nm/kg", "hip_flexion_moment", "hip_flexion_moment_l_nm_per_kg", 1.0),
    ("Knee flexion moment", "Nm/kg", "knee_flexion_moment", "knee_flexion_moment_l_nm_per_kg",
     1.0),
    ("Ankle dorsiflexion moment", "Nm/kg", "ankle_dorsiflexion_moment",
     "ankle_dorsiflexion_moment_l_nm_per_kg", 1.0),
    ("Vertical GRF", "BW", "grf_vertical", "grf_vertical_l_bw", 1.0),
    ("Hip power", "W/kg", "hip_power", "hip_flexion_power_l_w_per_kg", 1.0),
    ("Ankle power", "W/kg", "ankle_power", "ankle_dorsiflexion_power_l_w_per_kg", 1.0),
)
_SIMULATED = "tab:blue"
_SOURCES = {"bovi2011_adults": ("adults, Bovi 2011", "tab:green", 0.3),
            "winter_adults": ("adults, Winter", "0.4", 0.35),
            "schwartz2008_children": ("children, Schwartz 2008", "tab:orange", 0.2)}
"""Normative source -> (legend name, colour, opacity of its mean ± SD band)."""
_VISIBLE_SD = 0.02
"""Smallest simulated SD (its cycle mean, as a share of the mean curve's range in some panel) that
the legend calls a band: 2 % is a few pixels at the figure's size."""


def _nearest(bands: list[reference.Band], speed_star: float) -> reference.Band:
    return min(bands, key=lambda band: abs(band.speed_star - speed_star))


def _adult_and_child_bands(variable: str, speed_star: float) -> list[reference.Band]:
    """The adults' and, for kinetics, the children's band."""
    by_source: dict[str, list[reference.Band]] = {}
    for band in reference.normative_bands(variable):
        by_source.setdefault(band.source, []).append(band)
    if "bovi2011_adults" in by_source:
        adults = _nearest(by_source["bovi2011_adults"], speed_star)
    else:
        adults = next(b for b in by_source["winter_adults"] if b.speed_label == "natural")
    out = [adults]
    if "schwartz2008_children" in by_source:
        out.append(_nearest(by_source["schwartz2008_children"], speed_star))
    return out


def gait_cycle_figure(trajectory: Trajectory, id_result: IDResult,
                      path: str | os.PathLike[str]) -> Figure:
    """Draw the gait-cycle figure (module docstring), save it at `path` in its suffix's format
    (`exosim.files.figure_format`) and return it.

    Raises:
        ValueError: when the record holds no complete left stride (nothing is written).
    """
    columns = gait_columns(trajectory, id_result)
    strides = stride_windows(columns["heel_strike_l"])
    if not strides:
        raise ValueError("the gait-cycle plot needs at least one complete left stride (two left "
                         "heel strikes); use a longer record")
    pct = np.linspace(0.0, 100.0, DEFAULT_POINTS)
    toe_off_pct = 100 * np.mean([columns["stance_l"][s][:-1].mean() for s in strides])
    speeds = np.concatenate([columns["speed_m_s"][s] for s in strides])
    height = trajectory.subject.height_m
    speed_star = reference.dimensionless_speed(float(np.median(speeds)),
                                               reference.LEG_LENGTH_OVER_HEIGHT * height)

    figure = Figure(figsize=(12, 10), dpi=110, layout="constrained")
    axes = figure.subplots(3, 3, sharex=True).ravel()
    legend: dict[str, object] = {}
    sd_visible = False
    for ax, (title, unit, variable, column, factor) in zip(axes, _PANELS, strict=True):
        for band in _adult_and_child_bands(variable, speed_star):
            name, colour, alpha = _SOURCES[band.source]
            low, high = (band.mean - band.sd) * factor, (band.mean + band.sd) * factor
            ax.fill_between(band.pct, low, high, color=colour, alpha=alpha, linewidth=0)
            legend.setdefault(f"{name} ({band.speed_label}) mean ± SD",
                              Patch(color=colour, alpha=alpha))
        mean, sd = mean_sd(normalise(columns[column] * factor, strides))
        if len(strides) > 1:
            ax.fill_between(pct, mean - sd, mean + sd, color=_SIMULATED, alpha=0.3, linewidth=0)
            sd_visible |= bool(np.nanmean(sd) > _VISIBLE_SD * np.ptp(mean))
        (simulated,) = ax.plot(pct, mean, color=_SIMULATED, linewidth=1.8)
        ax.axhline(0.0, color="0.7", linewidth=0.6)
        ax.axvline(toe_off_pct, color="0.3", linestyle=":", linewidth=1.0)
        ax.set_title(f"{title}, {unit}")
        ax.set_xlim(0, 100)
    for ax in axes[-3:]:
        ax.set_xlabel("left gait cycle, % (heel strike to heel strike)")
    low, high = speeds.min(), speeds.max()
    speed = f"{low:.2f} m/s" if np.isclose(low, high) else f"{low:.2f}-{high:.2f} m/s"
    subject = trajectory.subject
    figure.suptitle(f"Reference gait and inverse dynamics, left leg: {subject.height_m:.2f} m, "
                    f"{subject.mass_kg:.0f} kg, {subject.sex}, style {subject.seed}, {speed} "
                    f"(v* {speed_star:.2f}); dotted: toe off")
    legend[f"simulated mean ± SD, {len(strides)} strides" if sd_visible else
           f"simulated mean, {len(strides)} stride(s) (SD too small to show)"] = simulated
    figure.legend(list(legend.values()), list(legend), loc="outside lower center", ncol=3,
                  frameon=False)
    write_figure_atomic(path, figure)
    return figure
