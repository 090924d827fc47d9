"""Compare exosim's kinematics-only hip flexion moments with OpenSim's own inverse dynamics.

Data: OpenSim subject01 (opensim-models, Gait10dof18musc), default `<repo>/../shared/data/
opensim_subject01/`: `subject01_walk_IK.mot` (joint angles, 60 Hz, 2.5 s of treadmill walking) and
`subject01_walk_ID.sto` (OpenSim's ID with the measured force plates, N·m, + = flexor, the same
sign as exosim's hip flexion moment).

exosim runs `exosim.measured.trajectory_from_kinematics` (6 Hz zero-lag low-pass, stance detected
from the feet's motion) and `exosim.dynamics.inverse_dynamics` on its own model of the subject:
mass 72.6 kg (the sum of subject01.osim's bodies), height 1.9 m. The height is not recorded: the
data's `subject.json` estimates ~1.9 m from the static trial's acromion height (1.555 m / 0.818,
Drillis-Contini), uncertain by roughly ±0.1 m. Over 1.75-2.0 m the correlations below change by
< 0.02 and the RMSE by ~±0.05 Nm/kg. OpenSim's moments are divided by 72.6 kg; exosim's are
interpolated (linearly, from 100 Hz) onto the ID file's times; the statistics use every ID sample
inside exosim's time range.

Usage: `python scripts/compare_opensim_subject01.py [--ik FILE] [--id FILE] [--mass KG]
[--height M] [--plot PNG]`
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
from exosim.measured import trajectory_from_kinematics
from exosim.model import SIDES, build
from exosim.subject import Subject

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "opensim_subject01"
MASS_KG = 72.6  # sum of the 12 bodies of subject01.osim
HEIGHT_M = 1.9  # subject.json's height_note: acromion height / 0.818, uncertain (about ±0.1 m)


def compare(ik_path: str | os.PathLike[str], id_path: str | os.PathLike[str],
            mass_kg: float = MASS_KG, height_m: float = HEIGHT_M) -> dict:
    """exosim's hip flexion moments against OpenSim's, per side (`l`, `r`).

    Returns:
        `time_s` (N,) the ID file's times inside exosim's record, s; per side
        `exosim_{side}_nm_per_kg` and `opensim_{side}_nm_per_kg` (N,) moments, Nm/kg;
        `correlation_{side}` (Pearson) and `rmse_{side}_nm_per_kg`; and `info`, the
        trajectory's info (stance detection, belt speed, missing coordinates).
    """
    subject = Subject(height_m=height_m, mass_kg=mass_kg, name="opensim_subject01")
    trajectory = trajectory_from_kinematics(read_kinematics(ik_path), subject)
    result = inverse_dynamics(build(subject, exo=None, scene="none"), trajectory)
    reference = read_opensim_table(id_path)
    time = reference.time_s
    inside = (time >= trajectory.time_s[0]) & (time <= trajectory.time_s[-1])
    out = {"time_s": time[inside], "info": trajectory.info}
    for side in SIDES:
        ours = np.interp(time[inside], trajectory.time_s,
                         result.moment(f"hip_flexion_{side}") / result.mass_kg)
        theirs = reference.columns[f"hip_flexion_{side}_moment"][inside] / mass_kg
        out[f"exosim_{side}_nm_per_kg"] = ours
        out[f"opensim_{side}_nm_per_kg"] = theirs
        out[f"correlation_{side}"] = float(np.corrcoef(ours, theirs)[0, 1])
        out[f"rmse_{side}_nm_per_kg"] = float(np.sqrt(np.mean((ours - theirs) ** 2)))
    return out


def plot(comparison: dict, path: str | os.PathLike[str]) -> None:
    """Both sides' hip flexion moments over time, exosim against OpenSim, as a PNG."""
    figure = Figure(figsize=(8, 5), layout="constrained")
    axes = figure.subplots(2, 1, sharex=True)
    for ax, side in zip(axes, SIDES, strict=True):
        ax.plot(comparison["time_s"], comparison[f"opensim_{side}_nm_per_kg"], "k",
                label="OpenSim ID (force plates)")
        ax.plot(comparison["time_s"], comparison[f"exosim_{side}_nm_per_kg"], "C0",
                label="exosim (kinematics only)")
        ax.axhline(0.0, color="0.7", linewidth=0.8)
        ax.set_ylabel(f"hip flexion moment {side}\nNm/kg (+ flexor)")
        ax.set_title(f"{side}: r = {comparison[f'correlation_{side}']:.2f}, RMSE = "
                     f"{comparison[f'rmse_{side}_nm_per_kg']:.2f} Nm/kg", fontsize=9)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time, s")
    figure.savefig(path, format="png", dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ik", type=Path, default=DATA / "subject01_walk_IK.mot")
    parser.add_argument("--id", type=Path, default=DATA / "subject01_walk_ID.sto")
    parser.add_argument("--mass", type=float, default=MASS_KG, help="body mass, kg")
    parser.add_argument("--height", type=float, default=HEIGHT_M, help="standing height, m")
    parser.add_argument("--plot", type=Path, help="write the comparison figure here (PNG)")
    args = parser.parse_args()
    comparison = compare(args.ik, args.id, args.mass, args.height)
    rows = [(side, f"{comparison[f'correlation_{side}']:.3f}",
             f"{comparison[f'rmse_{side}_nm_per_kg']:.3f}",
             f"{comparison[f'opensim_{side}_nm_per_kg'].min():+.2f} / "
             f"{comparison[f'opensim_{side}_nm_per_kg'].max():+.2f}",
             f"{comparison[f'exosim_{side}_nm_per_kg'].min():+.2f} / "
             f"{comparison[f'exosim_{side}_nm_per_kg'].max():+.2f}") for side in SIDES]
    print(f"subject01, {args.mass:g} kg, {args.height:g} m, {len(comparison['time_s'])} samples; "
          f"belt speed estimate {comparison['info']['belt_speed_m_s']:.2f} m/s")
    print(tabulate(rows, headers=("side", "correlation", "RMSE Nm/kg", "OpenSim min / max",
                                  "exosim min / max"), tablefmt="github"))
    if args.plot:
        plot(comparison, args.plot)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
