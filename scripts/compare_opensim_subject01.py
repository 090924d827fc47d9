"""Compare exosim's inverse-dynamics hip, knee and ankle moments with OpenSim's own.

Data: OpenSim subject01 (opensim-models, Gait10dof18musc, copied into `tests/data`):
`subject01_walk_IK.mot` (joint angles, 60 Hz, 2.5 s of treadmill walking),
`subject01_walk_ID.sto` (OpenSim's ID with the measured force plates, N·m; hip + flexor, knee +
extensor, ankle + dorsiflexor) and `subject01_walk_grf.mot` (those force plates, 600 Hz).

exosim runs `exosim.measured.trajectory_from_kinematics` (6 Hz zero-lag low-pass) and
`exosim.dynamics.inverse_dynamics` on its own model of the subject: mass 72.6 kg (the sum of
subject01.osim's bodies), height 1.9 m. Without `--grf` the ground forces are estimated from the
kinematics and stance comes from the feet's motion; with `--grf` the measured forces are applied
and set the stance, as in OpenSim's ID. The height is not recorded: the data's `subject.json`
estimates ~1.9 m from the static trial's acromion height (1.555 m / 0.818, Drillis-Contini),
uncertain by roughly ±0.1 m. OpenSim's moments are divided by 72.6 kg, its knee moment negated
(exosim's knee moment is + in flexion); exosim's are interpolated (linearly, from 100 Hz) onto
the ID file's times; the statistics use every ID sample inside exosim's time range.

Usage: `python scripts/compare_opensim_subject01.py [--ik FILE] [--id FILE] [--grf FILE]
[--mass KG] [--height M] [--plot PNG]`
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from tabulate import tabulate

from exosim.dynamics import inverse_dynamics
from exosim.io import read_kinematics, read_opensim_table
from exosim.measured import read_ground_forces, trajectory_from_kinematics
from exosim.model import SIDES, build
from exosim.subject import Subject

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"
MASS_KG = 72.6  # sum of the 12 bodies of subject01.osim
HEIGHT_M = 1.9  # subject.json's height_note: acromion height / 0.818, uncertain (about ±0.1 m)
# exosim joint -> (OpenSim coordinate, sign of OpenSim's moment in exosim's convention).
JOINTS = {"hip": ("hip_flexion", "hip_flexion", 1.0), "knee": ("knee_flexion", "knee_angle", -1.0),
          "ankle": ("ankle_dorsiflexion", "ankle_angle", 1.0)}


def compare(ik_path: str | os.PathLike[str], id_path: str | os.PathLike[str],
            mass_kg: float = MASS_KG, height_m: float = HEIGHT_M,
            grf_path: str | os.PathLike[str] | None = None) -> dict:
    """exosim's sagittal moments against OpenSim's, per joint (`hip`, `knee`, `ankle`) and side
    (`l`, `r`); with `grf_path`, exosim applies those measured forces.

    Returns:
        `time_s` (N,) the ID file's times inside exosim's record, s; per joint and side
        `exosim_{joint}_{side}_nm_per_kg` and `opensim_{joint}_{side}_nm_per_kg` (N,) moments,
        Nm/kg (+ in exosim's joint direction), `correlation_{joint}_{side}` (Pearson) and
        `rmse_{joint}_{side}_nm_per_kg`; `residual_force_rms_bw` (exosim's pelvis residual
        force over the record) and `opensim_residual_force_rms_bw` (OpenSim's pelvis_tx/ty
        forces); `cop_shift_m` (None without forces); and `info`, the trajectory's info.
    """
    subject = Subject(height_m=height_m, mass_kg=mass_kg, name="opensim_subject01")
    grf = None if grf_path is None else read_ground_forces(grf_path)
    trajectory = trajectory_from_kinematics(read_kinematics(ik_path), subject, grf=grf)
    result = inverse_dynamics(build(subject, exo=None, scene="none"), trajectory, grf)
    reference = read_opensim_table(id_path)
    time = reference.time_s
    inside = (time >= trajectory.time_s[0]) & (time <= trajectory.time_s[-1])
    weight = mass_kg * 9.80665  # subject.json's gravity
    opensim_force = np.hypot(reference.columns["pelvis_tx_force"][inside],
                             reference.columns["pelvis_ty_force"][inside]) / weight
    out = {"time_s": time[inside], "info": trajectory.info, "cop_shift_m": result.cop_shift_m,
           "residual_force_rms_bw": float(np.sqrt(np.mean(np.sum(
               result.residual_force_bw ** 2, axis=1)))),
           "opensim_residual_force_rms_bw": float(np.sqrt(np.mean(opensim_force ** 2)))}
    for joint, (ours_name, theirs_name, sign) in JOINTS.items():
        for side in SIDES:
            ours = np.interp(time[inside], trajectory.time_s,
                             result.moment(f"{ours_name}_{side}") / result.mass_kg)
            theirs = sign * reference.columns[f"{theirs_name}_{side}_moment"][inside] / mass_kg
            key = f"{joint}_{side}"
            out[f"exosim_{key}_nm_per_kg"] = ours
            out[f"opensim_{key}_nm_per_kg"] = theirs
            out[f"correlation_{key}"] = float(np.corrcoef(ours, theirs)[0, 1])
            out[f"rmse_{key}_nm_per_kg"] = float(np.sqrt(np.mean((ours - theirs) ** 2)))
    return out


def plot(comparison: dict, path: str | os.PathLike[str], forces: str = "kinematics only",
         ) -> None:
    """Both sides' hip flexion moments over time, exosim (with `forces`) against OpenSim, as a
    PNG."""
    figure = Figure(figsize=(8, 5), layout="constrained")
    axes = figure.subplots(2, 1, sharex=True)
    for ax, side in zip(axes, SIDES, strict=True):
        ax.plot(comparison["time_s"], comparison[f"opensim_hip_{side}_nm_per_kg"], "k",
                label="OpenSim ID (force plates)")
        ax.plot(comparison["time_s"], comparison[f"exosim_hip_{side}_nm_per_kg"], "C0",
                label=f"exosim ({forces})")
        ax.axhline(0.0, color="0.7", linewidth=0.8)
        ax.set_ylabel(f"hip flexion moment {side}\nNm/kg (+ flexor)")
        ax.set_title(f"{side}: r = {comparison[f'correlation_hip_{side}']:.2f}, RMSE = "
                     f"{comparison[f'rmse_hip_{side}_nm_per_kg']:.2f} Nm/kg", fontsize=9)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time, s")
    figure.savefig(path, format="png", dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ik", type=Path, default=DATA / "subject01_walk_IK.mot")
    parser.add_argument("--id", type=Path, default=DATA / "subject01_walk_ID.sto")
    parser.add_argument("--grf", type=Path, help="apply these measured forces (e.g. "
                        f"{DATA / 'subject01_walk_grf.mot'}); default: kinematics only")
    parser.add_argument("--mass", type=float, default=MASS_KG, help="body mass, kg")
    parser.add_argument("--height", type=float, default=HEIGHT_M, help="standing height, m")
    parser.add_argument("--plot", type=Path, help="write the hip comparison figure here (PNG)")
    args = parser.parse_args()
    comparison = compare(args.ik, args.id, args.mass, args.height, args.grf)
    rows = [(joint, side, f"{comparison[f'correlation_{joint}_{side}']:.3f}",
             f"{comparison[f'rmse_{joint}_{side}_nm_per_kg']:.3f}",
             f"{comparison[f'opensim_{joint}_{side}_nm_per_kg'].min():+.2f} / "
             f"{comparison[f'opensim_{joint}_{side}_nm_per_kg'].max():+.2f}",
             f"{comparison[f'exosim_{joint}_{side}_nm_per_kg'].min():+.2f} / "
             f"{comparison[f'exosim_{joint}_{side}_nm_per_kg'].max():+.2f}")
            for joint in JOINTS for side in SIDES]
    forces = "kinematics only" if args.grf is None else f"measured forces {args.grf}"
    print(f"subject01, {args.mass:g} kg, {args.height:g} m, {len(comparison['time_s'])} samples, "
          f"{forces}; belt speed estimate {comparison['info']['belt_speed_m_s']:.2f} m/s")
    print(tabulate(rows, headers=("joint", "side", "correlation", "RMSE Nm/kg",
                                  "OpenSim min / max", "exosim min / max"), tablefmt="github"))
    shift = comparison["cop_shift_m"]
    print(f"pelvis residual force RMS: exosim {comparison['residual_force_rms_bw']:.3f} BW, "
          f"OpenSim {comparison['opensim_residual_force_rms_bw']:.3f} BW"
          + ("" if shift is None else f"; CoPs shifted {1000 * shift[0]:+.0f} / "
                                      f"{1000 * shift[1]:+.0f} mm (x / y) onto the model"))
    if args.plot:
        plot(comparison, args.plot, "kinematics only" if args.grf is None else "measured forces")
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
