"""Fit the speed-dependent reference gait of ``exosim.reference`` from published normative data.

Sources (tidy copies under ``--data``, default ``<repo>/../shared/data``; read only by this script):

- Bovi G, Rabuffetti M, Mazzoleni P, Ferrarin M (2011). A multiple-task gait analysis approach:
  kinematic, kinetic and EMG reference data for healthy young and adult subjects. Gait Posture
  33(1):6-13, supplement mmc3.xls, ADULT group, tasks XS, S, Natural, M, L: joint angles (8 curves)
  and spatiotemporal parameters. The backbone of the model.
- Schwartz MH, Rozumalski A, Trost JP (2008). The effect of walking speed on the gait of typically
  developing children. J Biomech 41(8):1639-1650, supplementary spreadsheet, 5 speed groups
  (children): dimensionless speed trend for the slow/fast anchors, trunk-minus-pelvis (lumbar)
  curves, and the moment, power and GRF bands.
- Winter DA (1991). The Biomechanics and Motor Control of Human Gait, 2nd ed., University of
  Waterloo Press: adult slow/natural/fast-cadence tables (as transcribed in EpicToolbox): ankle
  offset reference and the moment, power and GRF bands.
- Winter DA (2009). Biomechanics and Motor Control of Human Movement, 4th ed., Fig. 4.1
  (Drillis & Contini segment lengths): hip height = 0.530 x body height
  (``LEG_LENGTH_OVER_HEIGHT``).

Writes ``exosim/data/gait_reference.json`` (the model) and ``exosim/data/normative_bands.csv``
(comparison bands). Deterministic: no randomness, fixed rounding to 6 significant digits. The method
(conventions, offsets, anchors, speed model) is documented in ``exosim/reference.py``. Prints the
Fourier-fit and speed-model RMSE (deg) at every data speed.

Usage: ``python scripts/fit_gait_reference.py [--data PATH]``
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from exosim import fourier

REPO = Path(__file__).resolve().parents[1]
OUT_JSON = REPO / "exosim" / "data" / "gait_reference.json"
OUT_CSV = REPO / "exosim" / "data" / "normative_bands.csv"

G = 9.81  # m/s^2
LEG_LENGTH_OVER_HEIGHT = 0.530  # hip height / body height, Winter (2009) Fig. 4.1
N_HARMONICS = 10
POLY_DEGREE = 3
SPEED_STAR_RANGE = (0.15, 0.72)
X_CENTER = 0.5 * (SPEED_STAR_RANGE[0] + SPEED_STAR_RANGE[1])
X_SCALE = 0.5 * (SPEED_STAR_RANGE[1] - SPEED_STAR_RANGE[0])
STANCE_WINDOW_PCT = 60.0  # ankle offset: match Winter's natural-cadence mean over 0-60 % cycle

BOVI_TASKS = ("XS", "S", "Natural", "M", "L")
SCHWARTZ_GROUPS = ("Very Slow", "Slow", "Free", "Fast", "Very Fast")
WINTER_CADENCES = ("slow", "natural", "fast")

LEG_JOINTS = (
    "pelvis_tilt",
    "pelvis_obliquity",
    "pelvis_rotation",
    "hip_flexion",
    "hip_adduction",
    "hip_rotation",
    "knee_flexion",
    "ankle_dorsiflexion",
)
LUMBAR_JOINTS = ("lumbar_extension", "lumbar_bending", "lumbar_rotation")
JOINTS = LEG_JOINTS + LUMBAR_JOINTS

# Source labels of the leg curves (identical in Bovi and Schwartz).
LEG_LABELS = {
    "pelvis_tilt": "Pelvic Ant/Posterior Tilt",
    "pelvis_obliquity": "Pelvic Up/Down Obliquity",
    "pelvis_rotation": "Pelvic Int/External Rotation",
    "hip_flexion": "Hip Flex/Extension",
    "hip_adduction": "Hip Ad/Abduction",
    "hip_rotation": "Hip Int/External Rotation",
    "knee_flexion": "Knee Flex/Extension",
    "ankle_dorsiflexion": "Ankle Dorsi/Plantarflexion",
}
# lumbar joint -> (trunk label, pelvis label, sign): lumbar = sign * (trunk - pelvis).
LUMBAR_LABELS = {
    "lumbar_extension": ("Trunk Ant/Posterior Tilt", "Pelvic Ant/Posterior Tilt", -1.0),
    "lumbar_bending": ("Trunk Up/Down Obliquity", "Pelvic Up/Down Obliquity", -1.0),
    "lumbar_rotation": ("Trunk Int/External Rotation", "Pelvic Int/External Rotation", 1.0),
}
TIMING = ("cadence_star", "step_length_star", "stance_fraction", "double_support_fraction")

Curves = dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]]


def sig(x: float, digits: int = 6) -> float:
    """Round to ``digits`` significant digits."""
    return float(f"{x:.{digits}g}")


def read_curves(path: Path, condition: str) -> Curves:
    """Long-format curve file -> {(variable, condition): (pct, mean, sd)}, sorted by pct."""
    rows: dict[tuple[str, str], list[tuple[float, float, float]]] = defaultdict(list)
    with path.open() as f:
        for r in csv.DictReader(f):
            sd = float(r["sd"]) if r["sd"] else math.nan
            rows[(r["variable"], r[condition])].append((float(r["pct"]), float(r["mean"]), sd))
    out = {}
    for key, values in rows.items():
        a = np.array(sorted(values))
        out[key] = (a[:, 0], a[:, 1], a[:, 2])
    return out


def fourier_design(pct: np.ndarray) -> np.ndarray:
    """Design matrix [1, cos 2pi k phi, sin 2pi k phi, ...] for phase phi = pct / 100."""
    return fourier.basis(pct / 100.0, N_HARMONICS)


def fourier_fit(pct: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares Fourier coefficients [a0, a1, b1, ...] of y(pct), all points equal weight."""
    return np.linalg.lstsq(fourier_design(pct), y, rcond=None)[0]


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def xnorm(speed_star: np.ndarray | float) -> np.ndarray:
    return (np.asarray(speed_star) - X_CENTER) / X_SCALE


def poly_fit(speed_star: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Least-squares polynomial in x = (v* - X_CENTER) / X_SCALE; (degree+1, ...), ascending."""
    v = values.reshape(len(speed_star), -1)
    coef = np.polynomial.polynomial.polyfit(xnorm(speed_star), v, POLY_DEGREE)
    return coef.reshape((POLY_DEGREE + 1, *values.shape[1:]))


def poly_eval(coef: np.ndarray, speed_star: float) -> np.ndarray:
    return np.polynomial.polynomial.polyval(xnorm(speed_star), coef)


def check_positive(name: str, coef: np.ndarray) -> None:
    """Raise if a fitted SD polynomial is not positive over SPEED_STAR_RANGE."""
    grid = np.linspace(*SPEED_STAR_RANGE, 58)
    if np.any(poly_eval(coef, grid) <= 0.0):
        raise ValueError(f"{name}: SD model not positive over the speed range")


def row(table: list[dict[str, str]], parameter: str, task: str) -> dict[str, str]:
    (r,) = [r for r in table if r["parameter"] == parameter and r["task"] == task]
    return r


# --------------------------------------------------------------------------------------------------
# Speeds and spatiotemporal data
# --------------------------------------------------------------------------------------------------


def bovi_timing(table: list[dict[str, str]]) -> dict[str, dict[str, np.ndarray]]:
    """Per-task v*, heights, timing means and SDs (dimensionless) from Bovi's Parameters sheet."""
    out: dict[str, dict[str, np.ndarray]] = {"mean": {}, "sd": {}}
    keys = ("height_m", "speed_star", *TIMING)
    for k in keys:
        out["mean"][k] = np.empty(len(BOVI_TASKS))
        out["sd"][k] = np.empty(len(BOVI_TASKS))
    for i, task in enumerate(BOVI_TASKS):
        height = float(row(table, "Stride length", task)["mean"]) / (
            float(row(table, "Stride length / BH", task)["mean"]) / 100.0
        )
        leg = LEG_LENGTH_OVER_HEIGHT * height
        speed = row(table, "Gait speed / BH", task)
        cadence = row(table, "Cadence", task)
        step = next(
            r
            for r in table
            if r["parameter"] == "Step length" and r["unit"] == "m" and r["task"] == task
        )
        stance = row(table, "Stance time", task)
        ds = row(table, "First double support time", task)
        per_step = math.sqrt(leg / G) / 60.0  # steps/min -> cadence*
        vals = {
            "height_m": (height, math.nan),
            "speed_star": (
                float(speed["mean"]) / 100.0 * height / math.sqrt(G * leg),
                float(speed["sd"]) / 100.0 * height / math.sqrt(G * leg),
            ),
            "cadence_star": (float(cadence["mean"]) * per_step, float(cadence["sd"]) * per_step),
            "step_length_star": (float(step["mean"]) / leg, float(step["sd"]) / leg),
            "stance_fraction": (float(stance["mean"]) / 100.0, float(stance["sd"]) / 100.0),
            "double_support_fraction": (float(ds["mean"]) / 100.0, float(ds["sd"]) / 100.0),
        }
        for k, (m, s) in vals.items():
            out["mean"][k][i] = m
            out["sd"][k][i] = s
    return out


def schwartz_timing(data: Path) -> dict[str, dict[str, np.ndarray]]:
    """Per-group v*, timing means and SDs (dimensionless) from Schwartz's speeds and events."""
    with (data / "schwartz2008" / "speeds.csv").open() as f:
        speeds = {r["speed_group"]: r for r in csv.DictReader(f)}
    with (data / "schwartz2008" / "cycle_events.csv").open() as f:
        events = {(r["event"], r["speed_group"]): r for r in csv.DictReader(f)}
    out: dict[str, dict[str, np.ndarray]] = {"mean": {}, "sd": {}}
    fields = {
        "speed_star": lambda g, s: float(speeds[g][f"speed_star_{s}"]),
        "cadence_star": lambda g, s: float(speeds[g][f"cadence_star_{s}"]),
        "step_length_star": lambda g, s: float(speeds[g][f"step_length_star_{s}"]),
        "stance_fraction": lambda g, s: (
            float(events[("Ipsilateral Foot Off", g)][f"{s}_pct_cycle"]) / 100.0
        ),
        "double_support_fraction": lambda g, s: (
            float(events[("Opposite Foot Off", g)][f"{s}_pct_cycle"]) / 100.0
        ),
    }
    for k, get in fields.items():
        out["mean"][k] = np.array([get(g, "mean") for g in SCHWARTZ_GROUPS])
        out["sd"][k] = np.array([get(g, "sd") for g in SCHWARTZ_GROUPS])
    return out


# --------------------------------------------------------------------------------------------------
# Angle mapping to the humanoid convention (deg)
# --------------------------------------------------------------------------------------------------


def map_leg(
    curves: Curves, cond: str, tilt_sign: float, tilt_offset: float, ankle_offset: float
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Leg/pelvis curves of one condition in the humanoid convention: joint -> (pct, mean, sd), deg.

    anterior tilt = tilt_sign * source tilt; pelvis_tilt = anterior tilt - tilt_offset;
    hip_flexion = hip - tilt_offset (thigh angle in the lab preserved); ankle + ankle_offset.
    """
    out = {}
    for joint, label in LEG_LABELS.items():
        pct, mean, sd = curves[(label, cond)]
        if joint == "pelvis_tilt":
            mean = tilt_sign * mean - tilt_offset
        elif joint == "hip_flexion":
            mean = mean - tilt_offset
        elif joint == "ankle_dorsiflexion":
            mean = mean + ankle_offset
        out[joint] = (pct, mean, sd)
    return out


def map_lumbar(curves: Curves, cond: str) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Schwartz trunk (lab) minus pelvis, cycle mean removed; SD = the trunk's SD (proxy)."""
    out = {}
    for joint, (trunk, pelvis, sign) in LUMBAR_LABELS.items():
        pct, mt, st = curves[(trunk, cond)]
        mean = sign * (mt - curves[(pelvis, cond)][1])
        mean = mean - np.mean(mean[:-1])  # pct 0..100 duplicates the end point
        out[joint] = (pct, mean, st)
    return out


def offsets(bovi: Curves, winter: Curves) -> tuple[float, float]:
    """(static anterior tilt, ankle offset) in deg, both from Bovi's Natural task."""
    tilt_pct, tilt, _ = bovi[(LEG_LABELS["pelvis_tilt"], "Natural")]
    static_tilt = float(np.mean(-tilt[tilt_pct < 100]))
    b_pct, b_ankle, _ = bovi[(LEG_LABELS["ankle_dorsiflexion"], "Natural")]
    w_pct, w_ankle, _ = winter[("Ankle", "natural")]
    ankle_offset = float(
        np.mean(w_ankle[w_pct <= STANCE_WINDOW_PCT]) - np.mean(b_ankle[b_pct <= STANCE_WINDOW_PCT])
    )
    return static_tilt, ankle_offset


# --------------------------------------------------------------------------------------------------
# Anchors and speed model
# --------------------------------------------------------------------------------------------------


def anchor(
    bovi_value: np.ndarray,
    bovi_speed: float,
    schwartz_values: np.ndarray,
    schwartz_speed: np.ndarray,
    group: int,
    neighbour: int,
) -> np.ndarray:
    """Bovi end value + Schwartz change from Bovi's end speed to Schwartz group ``group``.

    Schwartz at ``bovi_speed`` is interpolated linearly between ``group`` and ``neighbour``.
    """
    w = (bovi_speed - schwartz_speed[group]) / (schwartz_speed[neighbour] - schwartz_speed[group])
    at_bovi = (1.0 - w) * schwartz_values[group] + w * schwartz_values[neighbour]
    return bovi_value + (schwartz_values[group] - at_bovi)


def with_anchors(
    bovi_speed: np.ndarray,
    bovi_values: np.ndarray,
    s_speed: np.ndarray,
    s_values: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Bovi's 5 tasks plus the slow (Schwartz Very Slow) and fast (Very Fast) anchors."""
    slow = anchor(bovi_values[0], bovi_speed[0], s_values, s_speed, 0, 1)
    fast = anchor(bovi_values[-1], bovi_speed[-1], s_values, s_speed, 4, 3)
    speeds = np.concatenate([[s_speed[0]], bovi_speed, [s_speed[4]]])
    return speeds, np.concatenate([slow[None], bovi_values, fast[None]])


def fit_all(data: Path) -> tuple[dict, list[str], dict, dict]:
    """Fit the model; returns (model JSON, report lines, Bovi mapped curves, Bovi timing)."""
    bovi = read_curves(data / "bovi2011_adults" / "kinematics.csv", "task")
    schw = read_curves(data / "schwartz2008" / "kinematics.csv", "speed_group")
    winter = read_curves(data / "winter" / "angles.csv", "cadence")
    with (data / "bovi2011_adults" / "spatiotemporal.csv").open() as f:
        table = [r for r in csv.DictReader(f) if r["source_sheet"] == "Parameters"]
    bt = bovi_timing(table)
    st = schwartz_timing(data)
    b_speed = bt["mean"]["speed_star"]
    s_speed = st["mean"]["speed_star"]
    static_tilt, ankle_offset = offsets(bovi, winter)
    report = [
        f"Bovi heights (m) {np.round(bt['mean']['height_m'], 4).tolist()}",
        f"Bovi v* {np.round(b_speed, 4).tolist()}  (L = {LEG_LENGTH_OVER_HEIGHT} H)",
        "Bovi v* check cadence* x step length* "
        f"{np.round(bt['mean']['cadence_star'] * bt['mean']['step_length_star'], 4).tolist()}",
        f"Schwartz v* {np.round(s_speed, 4).tolist()}",
        f"static anterior pelvic tilt removed {static_tilt:.3f} deg; "
        f"ankle offset {ankle_offset:+.3f} deg",
    ]

    b_map = {t: map_leg(bovi, t, -1.0, static_tilt, ankle_offset) for t in BOVI_TASKS}
    s_map = {g: map_leg(schw, g, 1.0, 0.0, 0.0) for g in SCHWARTZ_GROUPS}
    s_lum = {g: map_lumbar(schw, g) for g in SCHWARTZ_GROUPS}

    joints_out = {}
    report.append(
        f"\nFourier fit RMSE (deg), K = {N_HARMONICS}; speed model RMSE (deg), degree "
        f"{POLY_DEGREE}, vs data curve [vs anchor curve for Schwartz-derived points]"
    )
    for joint in JOINTS:
        if joint in LEG_JOINTS:
            b_coef = np.array([fourier_fit(*b_map[t][joint][:2]) for t in BOVI_TASKS])
            s_coef = np.array([fourier_fit(*s_map[g][joint][:2]) for g in SCHWARTZ_GROUPS])
            b_sd = np.array([np.mean(b_map[t][joint][2][:-1]) for t in BOVI_TASKS])
            s_sd = np.array([np.mean(s_map[g][joint][2][:-1]) for g in SCHWARTZ_GROUPS])
            speeds, coefs = with_anchors(b_speed, b_coef, s_speed, s_coef)
            _, sds = with_anchors(b_speed, b_sd, s_speed, s_sd)
            labels = ["anchor VS", *BOVI_TASKS, "anchor VF"]
            curves = [None, *(b_map[t][joint][:2] for t in BOVI_TASKS), None]
        else:
            coefs = np.array([fourier_fit(*s_lum[g][joint][:2]) for g in SCHWARTZ_GROUPS])
            sds = np.array([np.mean(s_lum[g][joint][2][:-1]) for g in SCHWARTZ_GROUPS])
            speeds, labels = s_speed, list(SCHWARTZ_GROUPS)
            curves = [s_lum[g][joint][:2] for g in SCHWARTZ_GROUPS]
        coef_poly = poly_fit(speeds, coefs)
        sd_poly = poly_fit(speeds, sds)
        check_positive(joint, sd_poly)
        parts = []
        for v, label, curve, c in zip(speeds, labels, curves, coefs, strict=True):
            model = poly_eval(coef_poly, v)
            if curve is None:  # anchor: compare with the anchor's own Fourier curve
                design = fourier_design(np.arange(0.0, 101.0))
                parts.append(f"{label} [{rmse(design @ model, design @ c):.2f}]")
            else:
                pct, y = curve
                design = fourier_design(pct)
                parts.append(
                    f"{label} fourier {rmse(design @ c, y):.2f} model {rmse(design @ model, y):.2f}"
                )
        report.append(f"{joint:19s} " + "; ".join(parts))
        joints_out[joint] = {
            "coef_poly_rad": [[sig(x) for x in np.deg2rad(r)] for r in coef_poly],
            "sd_poly_rad": [sig(x) for x in np.deg2rad(sd_poly)],
            "data_speed_star": [sig(v) for v in speeds],
            "data_labels": labels,
        }

    timing_out = {}
    report.append("\nTiming: value at data speeds, model (data); SD model (data)")
    for k in TIMING:
        speeds, means = with_anchors(b_speed, bt["mean"][k], s_speed, st["mean"][k])
        _, sds = with_anchors(b_speed, bt["sd"][k], s_speed, st["sd"][k])
        mean_poly, sd_poly = poly_fit(speeds, means), poly_fit(speeds, sds)
        check_positive(k, sd_poly)
        cells = [
            f"{v:.3f}: {poly_eval(mean_poly, v):.4f} ({m:.4f}); "
            f"{poly_eval(sd_poly, v):.4f} ({s:.4f})"
            for v, m, s in zip(speeds, means, sds, strict=True)
        ]
        report.append(f"{k}\n  " + "\n  ".join(cells))
        timing_out[k] = {
            "mean_poly": [sig(x) for x in mean_poly],
            "sd_poly": [sig(x) for x in sd_poly],
        }

    model = {
        "description": "exosim reference gait; written by scripts/fit_gait_reference.py; see "
        "exosim/reference.py for conventions and method",
        "sources": [
            "Bovi G et al. (2011) Gait Posture 33(1):6-13, adult group (angles, timing)",
            "Schwartz MH et al. (2008) J Biomech 41(8):1639-1650, children (speed trend, lumbar)",
            "Winter DA (1991) Biomechanics and Motor Control of Human Gait (ankle offset)",
            "Winter DA (2009) Biomechanics and Motor Control of Human Movement, Fig. 4.1 (0.530 H)",
        ],
        "g": G,
        "leg_length_over_height": LEG_LENGTH_OVER_HEIGHT,
        "n_harmonics": N_HARMONICS,
        "speed_star_range": list(SPEED_STAR_RANGE),
        "poly_x_center": X_CENTER,
        "poly_x_scale": X_SCALE,
        "static_anterior_tilt_deg": sig(static_tilt),
        "ankle_offset_deg": sig(ankle_offset),
        "bovi_speed_star": {t: sig(v) for t, v in zip(BOVI_TASKS, b_speed, strict=True)},
        "bovi_height_m": {
            t: sig(h) for t, h in zip(BOVI_TASKS, bt["mean"]["height_m"], strict=True)
        },
        "schwartz_speed_star": {g: sig(v) for g, v in zip(SCHWARTZ_GROUPS, s_speed, strict=True)},
        "joints": joints_out,
        "timing": timing_out,
    }
    return model, report, b_map, bt


# --------------------------------------------------------------------------------------------------
# Normative bands
# --------------------------------------------------------------------------------------------------


def _read_sto(path: Path) -> dict[str, np.ndarray]:
    """Columns of an OpenSim .mot/.sto file (header up to `endheader`), by name."""
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip() == "endheader") + 1
    names = lines[start].split()
    values = np.array([[float(x) for x in line.split()] for line in lines[start + 1:]
                       if line.strip()])
    return dict(zip(names, values.T, strict=True))


def subject01_rows(folder: Path) -> list[tuple]:
    """OpenSim subject01's one complete stride per leg (foot strike to foot strike, from the
    events in subject.json), averaged over the two legs, 51 points: its inverse dynamics' hip,
    knee and ankle moments (Nm/kg, knee flipped to + flexion) and its force plates' vertical and
    fore-aft ground force (BW). `sd` is the SD between the two strides."""
    meta = json.loads((folder / "subject.json").read_text())
    mass = meta["total_mass_kg"]
    moments = _read_sto(folder / "subject01_walk_ID.sto")
    plates = _read_sto(folder / "subject01_walk_grf.mot")
    events = meta["grf"]["foot_events_from_vertical_grf_20N"]
    pct = np.linspace(0.0, 100.0, 51)
    # (variable, column per side given its OpenSim side letter, source table, scale, unit)
    specs = [
        ("hip_flexion_moment", "hip_flexion_{}_moment", moments, 1.0 / mass, "Nm/kg"),
        ("knee_flexion_moment", "knee_angle_{}_moment", moments, -1.0 / mass, "Nm/kg"),
        ("ankle_dorsiflexion_moment", "ankle_angle_{}_moment", moments, 1.0 / mass, "Nm/kg"),
        ("grf_vertical", "{}ground_force_vy", plates, 1.0 / (mass * G), "BW"),
        ("grf_fore_aft", "{}ground_force_vx", plates, 1.0 / (mass * G), "BW"),
    ]
    plate_prefix = {"r": "", "l": "1_"}  # ground_* act on calcn_r, 1_ground_* on calcn_l
    rows = []
    for variable, column, table, scale, unit in specs:
        strides = []
        for side, name in (("r", "right"), ("l", "left")):
            first, last = events[name]["foot_strikes_s"]
            key = column.format(plate_prefix[side] if table is plates else side)
            t = table["time"]
            strides.append(scale * np.interp(first + pct / 100 * (last - first), t, table[key]))
        mean, sd = np.mean(strides, 0), np.std(strides, 0)
        rows += [("opensim_subject01", variable, "trial", math.nan, p, m, d, unit)
                 for p, m, d in zip(pct, mean, sd, strict=True)]
    return rows


def write_bands(data: Path, b_map: dict, bt: dict, path: Path) -> int:
    """Comparison bands in the humanoid's names and signs; returns the number of rows."""
    rows: list[tuple] = []
    for i, task in enumerate(BOVI_TASKS):
        for joint in ("hip_flexion", "knee_flexion", "ankle_dorsiflexion"):
            pct, mean, sd = b_map[task][joint]
            v = bt["mean"]["speed_star"][i]
            rows += [
                ("bovi2011_adults", joint, task, v, p, np.deg2rad(m), np.deg2rad(s), "rad")
                for p, m, s in zip(pct, mean, sd, strict=True)
            ]
    with (data / "schwartz2008" / "speeds.csv").open() as f:
        s_speed = {r["speed_group"]: float(r["speed_star_mean"]) for r in csv.DictReader(f)}
    # (file, Schwartz label, Winter label, name, sign, Winter scale, unit). Schwartz and Winter
    # moments: hip and knee + extensor, ankle + plantarflexor -> all flipped. Winter GRF N/kg -> BW.
    specs = [
        ("moments", "Hip Ext/Flexion", "Hip", "hip_flexion_moment", -1.0, 1.0, "Nm/kg"),
        ("moments", "Knee Ext/Flexion", "Knee", "knee_flexion_moment", -1.0, 1.0, "Nm/kg"),
        ("moments", "Ankle Dorsi/Plantarflexion", "Ankle", "ankle_dorsiflexion_moment", -1.0, 1.0,
         "Nm/kg"),
        ("grf", "Vertical", "Vertical", "grf_vertical", 1.0, 1.0 / G, "BW"),
        ("grf", "Anterior/Posterior", "Horizontal", "grf_fore_aft", 1.0, 1.0 / G, "BW"),
        ("powers", "Hip", "Hip", "hip_power", 1.0, 1.0, "W/kg"),
        ("powers", "Knee", "Knee", "knee_power", 1.0, 1.0, "W/kg"),
        ("powers", "Ankle", "Ankle", "ankle_power", 1.0, 1.0, "W/kg"),
    ]  # fmt: skip
    for file, s_label, w_label, name, sign, w_scale, unit in specs:
        schw = read_curves(data / "schwartz2008" / f"{file}.csv", "speed_group")
        for g in SCHWARTZ_GROUPS:
            pct, mean, sd = schw[(s_label, g)]
            rows += [
                ("schwartz2008_children", name, g, s_speed[g], p, sign * m, s, unit)
                for p, m, s in zip(pct, mean, sd, strict=True)
            ]
        wint = read_curves(data / "winter" / f"{file}.csv", "cadence")
        for c in WINTER_CADENCES:
            pct, mean, sd = wint[(w_label, c)]
            rows += [
                ("winter_adults", name, c, math.nan, p, sign * w_scale * m, w_scale * s, unit)
                for p, m, s in zip(pct, mean, sd, strict=True)
            ]
    rows += subject01_rows(data / "opensim_subject01")
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(("source", "variable", "speed_label", "speed_star", "pct", "mean", "sd", "unit"))
        for src, var, label, v, p, m, s, unit in rows:
            vs = "" if math.isnan(v) else f"{v:.4f}"
            w.writerow((src, var, label, vs, f"{p:g}", f"{m:.5g}", f"{s:.4g}", unit))
    return len(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    args = parser.parse_args()
    model, report, b_map, bt = fit_all(args.data)
    OUT_JSON.write_text(json.dumps(model, separators=(",", ":")) + "\n")
    n = write_bands(args.data, b_map, bt, OUT_CSV)
    print("\n".join(report))
    print(f"\nwrote {OUT_JSON} ({OUT_JSON.stat().st_size} B)")
    print(f"wrote {OUT_CSV} ({n} rows, {OUT_CSV.stat().st_size} B)")


if __name__ == "__main__":
    main()
