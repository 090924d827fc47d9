"""Segment masses, lengths, centres of mass and inertias from height, mass and sex.

Source: de Leva P (1996). Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters. J
Biomech 29(9):1223-1230. Table 4 (mass fractions, CoM positions and radii of gyration as fractions
of segment length) is committed as `exosim/data/deleva1996_{male,female}.csv`, copied from
BMClab/BMC (`data/BSP{male,female}_ZdeLeva.txt`, CC BY 4.0). Table 1's mean segment lengths (mm) for
its reference population (stature 1741 mm male, 1735 mm female) are `_DE_LEVA_LENGTHS_MM` below;
segment lengths scale with height.

Quantities de Leva does not give, each a fraction of height with its source:
ankle-joint height 0.039 and foot width 0.055 (Drillis & Contini 1966, as tabulated in Winter,
Biomechanics and Motor Control of Human Movement, Fig. 4.1); inter-hip-joint-centre distance 0.098
(about 0.17 m at 1.74 m, Harrington et al. 2007); shoulder-joint-centre distance 0.20; heel behind
the ankle 0.2 foot lengths.

Model segments: `pelvis` = de Leva's lower trunk (omphalion to mid-hip); `torso` = middle and upper
trunk, head and both arms lumped into one rigid body hanging at the sides (the model has no arm
swing); `thigh`, `shank`, `foot` per side. Frames in the upright standing pose: x forward, y left,
z up; each segment's origin at its proximal joint (pelvis: the hip-joint-centre midpoint).
Principal axes: x = antero-posterior ("sagittal" radius), y = medio-lateral ("transverse"),
z = longitudinal; for the horizontal foot the longitudinal axis is x, the sagittal-radius axis z.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from importlib import resources

import numpy as np

from exosim.subject import Subject

# de Leva 1996 Table 1: mean segment lengths (mm) of the reference population, and its stature.
_DE_LEVA_LENGTHS_MM = {
    "male": {"stature": 1741.0, "Head": 203.3, "Upper trunk": 170.7, "Middle trunk": 215.5,
             "Lower trunk": 145.7, "Upper arm": 281.7, "Forearm": 268.9, "Hand": 86.2,
             "Thigh": 422.2, "Shank": 434.0, "Foot": 258.1},
    "female": {"stature": 1735.0, "Head": 200.2, "Upper trunk": 142.5, "Middle trunk": 205.3,
               "Lower trunk": 181.5, "Upper arm": 275.1, "Forearm": 264.3, "Hand": 78.0,
               "Thigh": 368.5, "Shank": 432.3, "Foot": 228.3},
}
_BASE_SEGMENTS = ("Head", "Upper trunk", "Middle trunk", "Lower trunk", "Upper arm", "Forearm",
                  "Hand", "Thigh", "Shank", "Foot")
_PAIRED = ("Upper arm", "Forearm", "Hand", "Thigh", "Shank", "Foot")

ANKLE_HEIGHT_OVER_HEIGHT = 0.039
FOOT_WIDTH_OVER_HEIGHT = 0.055
HIP_WIDTH_OVER_HEIGHT = 0.098
SHOULDER_WIDTH_OVER_HEIGHT = 0.20
HEEL_BEHIND_ANKLE_OVER_FOOT_LENGTH = 0.2
SHOULDER_BELOW_SUPRASTERNALE_OVER_HEIGHT = 0.02


@dataclass(frozen=True)
class SegmentRow:
    """One row of de Leva's Table 4: fractions of body mass and of segment length."""

    name: str
    mass_fraction: float
    com_fraction: float  # from the origin (proximal or upper) endpoint
    rg_sagittal: float
    rg_transverse: float
    rg_longitudinal: float


def deleva_table(sex: str) -> dict[str, SegmentRow]:
    """de Leva 1996 Table 4 rows for `sex`, keyed by segment name."""
    text = resources.files("exosim.data").joinpath(f"deleva1996_{sex}.csv").read_text()
    rows = {}
    for record in csv.DictReader(text.splitlines()):
        rows[record["segment"]] = SegmentRow(
            name=record["segment"],
            mass_fraction=float(record["mass_fraction"]),
            com_fraction=float(record["com_fraction"]),
            rg_sagittal=float(record["rg_sagittal"]),
            rg_transverse=float(record["rg_transverse"]),
            rg_longitudinal=float(record["rg_longitudinal"]),
        )
    return rows


@dataclass(frozen=True)
class Inertial:
    """Mass properties of a rigid body in its own frame.

    Attributes:
        mass_kg: mass, kg.
        com_m: centre of mass in the body frame, m, shape (3,).
        inertia_kg_m2: inertia tensor about the CoM in body axes, kg·m², shape (3, 3).
    """

    mass_kg: float
    com_m: np.ndarray
    inertia_kg_m2: np.ndarray

    def mirrored(self) -> Inertial:
        """The same body reflected through the sagittal (x-z) plane: left <-> right."""
        flip = np.diag([1.0, -1.0, 1.0])
        return Inertial(self.mass_kg, flip @ self.com_m, flip @ self.inertia_kg_m2 @ flip)


def _combine(parts: list[Inertial]) -> Inertial:
    """One rigid body made of `parts` expressed in the same frame (parallel-axis theorem)."""
    mass = sum(p.mass_kg for p in parts)
    com = sum(p.mass_kg * p.com_m for p in parts) / mass
    inertia = np.zeros((3, 3))
    for p in parts:
        d = p.com_m - com
        inertia += p.inertia_kg_m2 + p.mass_kg * (d @ d * np.eye(3) - np.outer(d, d))
    return Inertial(mass, com, inertia)


@dataclass(frozen=True)
class BodyDimensions:
    """Lengths (m) and mass properties of the model's segments for one subject.

    Vertical lengths are joint-to-joint in the standing pose; the left-side inertials are those
    of the right side mirrored. `inertials` is keyed by model body name (`pelvis`, `torso`,
    `thigh_l`, ..., `foot_r`).
    """

    height_m: float
    ankle_height_m: float
    shank_m: float
    thigh_m: float
    pelvis_m: float  # hip-joint-centre midpoint to the lumbar joint (omphalion)
    lumbar_to_suprasternale_m: float
    head_m: float
    hip_width_m: float
    shoulder_width_m: float
    foot_length_m: float
    foot_width_m: float
    heel_behind_ankle_m: float
    inertials: dict[str, Inertial]

    @property
    def hip_height_m(self) -> float:
        """Hip-joint-centre height in standing, m: the leg length L of dimensionless speed."""
        return self.ankle_height_m + self.shank_m + self.thigh_m

    @property
    def total_mass_kg(self) -> float:
        return sum(i.mass_kg for i in self.inertials.values())


def _segment_inertial(row: SegmentRow, mass_kg: float, length_m: float, com_m: np.ndarray,
                      horizontal: bool = False) -> Inertial:
    radii = np.array([row.rg_sagittal, row.rg_transverse, row.rg_longitudinal]) * length_m
    if horizontal:  # the foot: long axis along x
        radii = radii[[2, 1, 0]]
    return Inertial(mass_kg, np.asarray(com_m, float), np.diag(mass_kg * radii**2))


def body_dimensions(subject: Subject) -> BodyDimensions:
    """Segment lengths and inertials of `subject`, scaled from de Leva 1996."""
    table = deleva_table(subject.sex)
    lengths_mm = _DE_LEVA_LENGTHS_MM[subject.sex]
    height = subject.height_m
    length = {name: lengths_mm[name] / lengths_mm["stature"] * height for name in _BASE_SEGMENTS}
    # The published fractions sum to 1 within rounding; normalise so the model's mass is exact.
    total_fraction = sum(table[s].mass_fraction * (2 if s in _PAIRED else 1)
                         for s in _BASE_SEGMENTS)
    mass = {s: table[s].mass_fraction / total_fraction * subject.mass_kg for s in _BASE_SEGMENTS}

    ankle_height = ANKLE_HEIGHT_OVER_HEIGHT * height
    foot_length = length["Foot"]
    heel_behind = HEEL_BEHIND_ANKLE_OVER_FOOT_LENGTH * foot_length
    shoulder_width = SHOULDER_WIDTH_OVER_HEIGHT * height

    def seg(name: str, com: list[float], horizontal: bool = False) -> Inertial:
        return _segment_inertial(table[name], mass[name], length[name], np.array(com), horizontal)

    def down(name: str, top_z: float) -> float:
        """CoM height of a vertical segment whose origin endpoint is at `top_z`."""
        return top_z - table[name].com_fraction * length[name]

    # Torso frame: origin at the lumbar joint (omphalion), z up.
    xyph = length["Middle trunk"]
    supr = xyph + length["Upper trunk"]
    vertex = height - (ankle_height + length["Shank"] + length["Thigh"] + length["Lower trunk"])
    shoulder = supr - SHOULDER_BELOW_SUPRASTERNALE_OVER_HEIGHT * height
    torso_parts = [
        seg("Middle trunk", [0, 0, down("Middle trunk", xyph)]),
        seg("Upper trunk", [0, 0, down("Upper trunk", supr)]),
        seg("Head", [0, 0, down("Head", vertex)]),
    ]
    for side in (1.0, -1.0):
        y = side * shoulder_width / 2
        elbow = shoulder - length["Upper arm"]
        wrist = elbow - length["Forearm"]
        torso_parts += [seg("Upper arm", [0, y, down("Upper arm", shoulder)]),
                        seg("Forearm", [0, y, down("Forearm", elbow)]),
                        seg("Hand", [0, y, down("Hand", wrist)])]

    foot_com_x = -heel_behind + table["Foot"].com_fraction * foot_length
    right = {
        "thigh": seg("Thigh", [0, 0, down("Thigh", 0.0)]),
        "shank": seg("Shank", [0, 0, down("Shank", 0.0)]),
        # The foot's CoM lies along the heel-toe line, a little above the sole.
        "foot": seg("Foot", [foot_com_x, 0, -0.6 * ankle_height], horizontal=True),
    }
    # Lower trunk: origin endpoint is the omphalion, above the hip-joint-centre midpoint.
    pelvis_com_z = length["Lower trunk"] * (1 - table["Lower trunk"].com_fraction)
    inertials = {"pelvis": seg("Lower trunk", [0, 0, pelvis_com_z]),
                 "torso": _combine(torso_parts)}
    for name, inertial in right.items():
        inertials[f"{name}_r"] = inertial
        inertials[f"{name}_l"] = inertial.mirrored()

    return BodyDimensions(
        height_m=height,
        ankle_height_m=ankle_height,
        shank_m=length["Shank"],
        thigh_m=length["Thigh"],
        pelvis_m=length["Lower trunk"],
        lumbar_to_suprasternale_m=supr,
        head_m=length["Head"],
        hip_width_m=HIP_WIDTH_OVER_HEIGHT * height,
        shoulder_width_m=shoulder_width,
        foot_length_m=foot_length,
        foot_width_m=FOOT_WIDTH_OVER_HEIGHT * height,
        heel_behind_ankle_m=heel_behind,
        inertials=inertials,
    )
