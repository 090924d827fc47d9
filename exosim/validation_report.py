"""The tables and figures of `exosim validate gait` (`exosim.validation`): a long table of every
curve match, a row of events and landmarks per person and speed, the headline table the README
shows, the worst person per speed for a cohort, and one figure per speed.

Files written by `write_report(checks, speeds, out)`:
- `matches.csv`: one row per person, speed, reference and variable (`CurveMatch` fields).
- `speeds.csv`: one row per person and speed (`speed_row`).
- `summary.md`: the headline table (`headline_rows`), and with several people the worst person
  per speed (`worst_rows`).
- `gait_<speed>.png`: the first person's mean curves on the references' bands, per speed.
"""

from __future__ import annotations

import csv
import io
from dataclasses import asdict
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from tabulate import tabulate

from exosim import reference
from exosim.files import write_figure_atomic, write_text_atomic
from exosim.strides import DEFAULT_POINTS
from exosim.validation import (
    VARIABLES,
    CurveMatch,
    SpeedCheck,
    match,
    reference_force_shape,
    references,
    simulated_force_shape,
    winter_group,
)

_STYLE = {  # source: (legend name, colour, band opacity; 0 draws the mean as a line)
    "winter_adults": ("adults, Winter", "0.35", 0.3),
    "schwartz2008_children": ("children, Schwartz 2008", "tab:orange", 0.2),
    "opensim_subject01": ("OpenSim subject01", "tab:green", 0.0),
}
_SIMULATED = "tab:blue"


def person_label(check: SpeedCheck) -> str:
    """The person's label (`Subject.label`)."""
    return check.subject.label


def matches(checks: list[SpeedCheck], speeds_m_s: tuple[float, ...]) -> list[tuple[SpeedCheck,
                                                                                  CurveMatch]]:
    """Every (check, curve match) of `checks` against its references."""
    return [(check, match(check, band)) for check in checks for variable in VARIABLES
            for band in references(check, variable, speeds_m_s)]


def speed_row(check: SpeedCheck) -> dict[str, float | str]:
    """Events and landmarks of one person at one speed, with Winter's matched group beside."""
    group = winter_group(check.speed_m_s)
    winter = reference_force_shape(
        *(next(b for b in reference.normative_bands(v, "winter_adults") if b.speed_label == group)
          for v in ("grf_vertical", "grf_fore_aft")))
    shape = simulated_force_shape(check)
    return {
        "person": person_label(check), "speed_m_s": check.speed_m_s,
        "speed_star": round(check.speed_star, 3), "n_strides": check.n_strides,
        "grf_peak1_bw": shape.peak1_bw, "grf_peak2_bw": shape.peak2_bw,
        "winter_group": group, "winter_peak1_bw": winter.peak1_bw,
        "winter_peak2_bw": winter.peak2_bw,
        "fore_aft_crossing_pct_of_stance": shape.crossing_pct_of_stance,
        "toe_off_published_pct": check.toe_off_published_pct,
        "toe_off_mask_pct": check.toe_off_mask_pct,
        "heel_strike_contact_pct": check.heel_strike_contact_pct,
        "toe_off_contact_pct": check.toe_off_contact_pct,
        "residual_force_rms_bw": check.residual_force_rms_bw,
        "residual_moment_rms_nm_per_kg": check.residual_moment_rms_nm_per_kg,
        "roughness_rms_nm_per_kg": check.roughness_rms_nm_per_kg,
        "roughness_max_nm_per_kg": check.roughness_max_nm_per_kg,
    }


def _find(found: list[tuple[SpeedCheck, CurveMatch]], check: SpeedCheck, source: str,
          variable: str) -> CurveMatch | None:
    return next((m for c, m in found if c is check and m.source == source
                 and m.variable == variable), None)


def headline_rows(checks: list[SpeedCheck], speeds_m_s: tuple[float, ...]) -> list[dict]:
    """Per person and speed: hip r / RMSE and knee, ankle r against Winter's group, hip r
    against Schwartz's, the vertical GRF peaks against Winter's, the fore-aft crossing, the
    contact timing against the published toe-off, the residuals and the roughness."""
    found = matches(checks, speeds_m_s)
    rows = []
    for check in checks:
        winter = {v: _find(found, check, "winter_adults", v) for v in VARIABLES}
        schwartz = _find(found, check, "schwartz2008_children", "hip_flexion_moment")
        row = speed_row(check)
        rows.append({
            "person": row["person"], "speed m/s": check.speed_m_s,
            "Winter": row["winter_group"],
            "hip r": winter["hip_flexion_moment"].r,
            "hip RMSE Nm/kg": winter["hip_flexion_moment"].rmse,
            "knee r": winter["knee_flexion_moment"].r,
            "ankle r": winter["ankle_dorsiflexion_moment"].r,
            "hip r Schwartz": schwartz.r,
            "vGRF peaks BW (Winter)": f"{row['grf_peak1_bw']:.2f} / {row['grf_peak2_bw']:.2f} "
                                      f"({row['winter_peak1_bw']:.2f} / "
                                      f"{row['winter_peak2_bw']:.2f})",
            "fore-aft 0 % stance": row["fore_aft_crossing_pct_of_stance"],
            "HS / TO contact % (published TO)": f"{row['heel_strike_contact_pct']:+.1f} / "
                                                f"{row['toe_off_contact_pct']:.1f} "
                                                f"({row['toe_off_published_pct']:.1f})",
            "residual BW / Nm/kg": f"{row['residual_force_rms_bw']:.3f} / "
                                   f"{row['residual_moment_rms_nm_per_kg']:.3f}",
            "roughness RMS / max Nm/kg": f"{row['roughness_rms_nm_per_kg']:.2f} / "
                                         f"{row['roughness_max_nm_per_kg']:.2f}",
        })
    return rows


def worst_rows(checks: list[SpeedCheck], speeds_m_s: tuple[float, ...]) -> list[dict]:
    """Per speed, the worst person of each headline figure (lowest r, largest error)."""
    found = matches(checks, speeds_m_s)
    rows = []
    for speed in speeds_m_s:
        at = [c for c in checks if c.speed_m_s == speed]

        def worst(source: str, variable: str, field: str, at: list[SpeedCheck] = at) -> float:
            values = [getattr(_find(found, c, source, variable), field) for c in at]
            return min(values) if field == "r" else max(values)

        shapes = [(simulated_force_shape(c), speed_row(c)) for c in at]
        rows.append({
            "speed m/s": speed, "people": len(at),
            "hip r (worst)": worst("winter_adults", "hip_flexion_moment", "r"),
            "hip RMSE Nm/kg (worst)": worst("winter_adults", "hip_flexion_moment", "rmse"),
            "knee r (worst)": worst("winter_adults", "knee_flexion_moment", "r"),
            "ankle r (worst)": worst("winter_adults", "ankle_dorsiflexion_moment", "r"),
            "hip r Schwartz (worst)": worst("schwartz2008_children", "hip_flexion_moment", "r"),
            "vGRF peak error BW (worst)": max(
                max(abs(s.peak1_bw - r["winter_peak1_bw"]), abs(s.peak2_bw - r["winter_peak2_bw"]))
                for s, r in shapes),
            "residual BW / Nm/kg (worst)":
                f"{max(c.residual_force_rms_bw for c in at):.3f} / "
                f"{max(c.residual_moment_rms_nm_per_kg for c in at):.3f}",
        })
    return rows


def _csv_text(rows: list[dict]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def table(rows: list[dict]) -> str:
    """`rows` as a GitHub-flavoured markdown table (2 decimals)."""
    return tabulate(rows, headers="keys", tablefmt="github", floatfmt=".2f")


def speed_figure(check: SpeedCheck, speeds_m_s: tuple[float, ...], path: Path) -> None:
    """The mean curves of `check` (± SD over strides) on every reference it is compared with."""
    pct = np.linspace(0.0, 100.0, DEFAULT_POINTS)
    figure = Figure(figsize=(15, 7), dpi=100, layout="constrained")
    axes = figure.subplots(2, 4, sharex=True).ravel()
    legend: dict[str, object] = {}
    for ax, (variable, (_, unit)) in zip(axes, VARIABLES.items(), strict=True):
        for band in references(check, variable, speeds_m_s):
            name, colour, alpha = _STYLE[band.source]
            label = f"{name} ({band.speed_label})"
            if alpha:
                ax.fill_between(band.pct, band.mean - band.sd, band.mean + band.sd, color=colour,
                                alpha=alpha, linewidth=0)
                legend.setdefault(label + " mean ± SD", Patch(color=colour, alpha=alpha))
            else:
                (line,) = ax.plot(band.pct, band.mean, color=colour, linestyle="--")
                legend.setdefault(label, line)
        mean, sd = check.curves[variable]
        ax.fill_between(pct, mean - sd, mean + sd, color=_SIMULATED, alpha=0.3, linewidth=0)
        ax.plot(pct, mean, color=_SIMULATED, linewidth=1.8)
        ax.axvline(check.toe_off_published_pct, color="0.3", linestyle=":", linewidth=1.0)
        ax.axhline(0.0, color="0.7", linewidth=0.6)
        ax.set_title(f"{variable.replace('_', ' ')}, {unit}")
        ax.set_xlim(0, 100)
    legend[f"simulated mean ± SD, {check.n_strides} strides"] = Line2D([], [], color=_SIMULATED)
    for ax in axes[4:]:
        ax.set_xlabel("left gait cycle, %")
    figure.suptitle(f"{person_label(check)} at {check.speed_m_s:.2f} m/s (v* "
                    f"{check.speed_star:.2f}): reference gait and inverse dynamics against the "
                    f"references; dotted: published toe off")
    figure.legend(list(legend.values()), list(legend), loc="outside lower center", ncol=4,
                  frameon=False)
    write_figure_atomic(path, figure)


def write_report(checks: list[SpeedCheck], speeds_m_s: tuple[float, ...], out: Path) -> str:
    """Writes the files of the module docstring into `out`; returns the summary's text."""
    out.mkdir(parents=True, exist_ok=True)
    found = matches(checks, speeds_m_s)
    write_text_atomic(out / "matches.csv", _csv_text(
        [{"person": person_label(c), "speed_m_s": c.speed_m_s, **asdict(m)} for c, m in found]))
    write_text_atomic(out / "speeds.csv", _csv_text([speed_row(c) for c in checks]))
    summary = "# exosim validate gait\n\n" + table(headline_rows(checks, speeds_m_s)) + "\n"
    if len({c.subject for c in checks}) > 1:
        summary += "\n## Worst person per speed\n\n" + table(worst_rows(checks, speeds_m_s)) + "\n"
    write_text_atomic(out / "summary.md", summary)
    first = checks[0].subject
    for check in (c for c in checks if c.subject == first):
        speed_figure(check, speeds_m_s, out / f"gait_{check.speed_m_s:.2f}.png")
    return summary
