"""Builds a subject's MuJoCo model, with or without the hip exoskeleton, on a chosen scene.

`build(subject)` loads the MJCF templates in `assets/mjcf/` into an `MjSpec`, rescales every body,
inertial, geom and site from the subject's de Leva segment parameters, attaches the exo with
`MjSpec` (no extra frame bodies; names `exo_*`), and compiles. Names are identical across subjects.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from exosim.anthropometry import BodyDimensions, Inertial, body_dimensions
from exosim.exo import ExoSpec
from exosim.subject import Subject

ASSETS_DIR = Path(__file__).resolve().parents[1] / "assets" / "mjcf"
SCENES = {"treadmill": "treadmill.xml", "none": "humanoid.xml"}
EXO_FILE = "hip_exo.xml"

G = 9.81
"""Standard gravity, m/s²: MuJoCo's default `opt.gravity` and every body weight (BW = m G)."""
SIDES = ("l", "r")
"""Leg sides, in the order of every (2,) left / right array."""
LUMBAR_JOINTS = ("lumbar_extension", "lumbar_bending", "lumbar_rotation")
LEG_JOINTS = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_flexion",
              "ankle_dorsiflexion", "subtalar_inversion")
HINGE_JOINTS = LUMBAR_JOINTS + tuple(f"{j}_{s}" for s in SIDES for j in LEG_JOINTS)
HIP_FLEXION_JOINTS = tuple(f"hip_flexion_{s}" for s in SIDES)
"""The joints the exo's motors drive and its encoders read (left, right)."""
HIP_COLUMNS = tuple(HINGE_JOINTS.index(j) for j in HIP_FLEXION_JOINTS)
"""Columns of the hip flexion joints in arrays over `HINGE_JOINTS`."""
SEGMENTS = ("pelvis", "torso", "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r")
FOOT_CONTACTS = ("heel", "mtp_medial", "mtp_lateral")

# Contact-sphere radii and forefoot positions, fractions of height / of foot length and width.
_HEEL_RADIUS = 0.012
_MTP_RADIUS = 0.008
_MTP_ALONG_FOOT = 0.73
_MTP_HALF_SPREAD = 0.35
# Visual girths, fractions of height at BMI 22.5, scaled by sqrt(BMI / 22.5).
_VISUAL_RADIUS = {"pelvis": 0.040, "torso": 0.070, "arm": 0.022, "thigh": 0.034, "shank": 0.025}
_MOTOR_OUTSIDE_THIGH_M = 0.04


@dataclass(frozen=True)
class HumanoidModel:
    """A compiled subject model and what it was built from.

    Attributes:
        model: the compiled `mujoco.MjModel`.
        spec: the `mujoco.MjSpec` it was compiled from.
        subject: the person.
        exo: the exo worn, or None for the no-exo model.
        dims: segment lengths and inertials used.
        scene: the scene name (`treadmill` or `none`).
    """

    model: mujoco.MjModel
    spec: mujoco.MjSpec
    subject: Subject
    exo: ExoSpec | None
    dims: BodyDimensions
    scene: str

    def to_xml(self) -> str:
        """Self-contained MJCF of this model (no includes, no external assets)."""
        return self.spec.to_xml()

    def person_mass_kg(self) -> float:
        """Mass of the person and everything they wear (the pelvis subtree), kg."""
        return float(self.model.body_subtreemass[self.model.body("pelvis").id])


def _load_spec(path: Path) -> mujoco.MjSpec:
    if not path.is_file():
        raise FileNotFoundError(f"MJCF asset not found: {path}")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except ValueError as error:
        raise ValueError(f"cannot load MJCF asset {path}: {error}") from error


def _set_inertial(body: mujoco.MjsBody, inertial: Inertial) -> None:
    moments, axes = np.linalg.eigh(inertial.inertia_kg_m2)
    if np.linalg.det(axes) < 0:
        axes[:, 0] *= -1
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, axes.flatten())
    body.mass = inertial.mass_kg
    body.ipos = inertial.com_m
    body.inertia = moments
    body.iquat = quat


def _scale_humanoid(spec: mujoco.MjSpec, dims: BodyDimensions, subject: Subject) -> None:
    """Rewrites positions, inertials, geoms and sites of the template for `dims`."""
    height = dims.height_m
    girth = np.sqrt(subject.bmi / 22.5)
    radius = {k: v * height * girth for k, v in _VISUAL_RADIUS.items()}
    half_hip = dims.hip_width_m / 2

    for name in SEGMENTS:
        _set_inertial(spec.body(name), dims.inertials[name])
    spec.body("pelvis").pos = [0, 0, dims.hip_height_m]
    spec.body("torso").pos = [0, 0, dims.pelvis_m]

    spec.geom("pelvis").fromto = [0, -half_hip, 0.3 * dims.pelvis_m,
                                  0, half_hip, 0.3 * dims.pelvis_m]
    spec.geom("pelvis").size = [radius["pelvis"], 0, 0]
    spec.site("exo_belt_mount").pos = [-1.2 * radius["torso"], 0, 0.4 * dims.pelvis_m]

    # Torso frame: origin at the lumbar joint. Vertex = stature minus everything below it.
    vertex = height - dims.hip_height_m - dims.pelvis_m
    shoulder = dims.lumbar_to_suprasternale_m - 0.02 * height
    spec.geom("torso").fromto = [0, 0, radius["torso"] * 0.5,
                                 0, 0, dims.lumbar_to_suprasternale_m - radius["torso"] * 0.5]
    spec.geom("torso").size = [radius["torso"], 0, 0]
    spec.geom("head").pos = [0, 0, vertex - dims.head_m / 2]
    spec.geom("head").size = [dims.head_m / 2, 0, 0]
    spec.site("vertex").pos = [0, 0, vertex]
    arm_end = shoulder - 0.366 * height  # upper arm + forearm + hand, de Leva male
    for side, sign in (("l", 1), ("r", -1)):
        y = sign * dims.shoulder_width_m / 2
        spec.geom(f"arm_{side}").fromto = [0, y, shoulder, 0, y, arm_end]
        spec.geom(f"arm_{side}").size = [radius["arm"], 0, 0]

    foot_back = -dims.heel_behind_ankle_m
    sole = -dims.ankle_height_m
    for side, sign in (("l", 1), ("r", -1)):
        spec.body(f"thigh_{side}").pos = [0, sign * half_hip, 0]
        spec.body(f"shank_{side}").pos = [0, 0, -dims.thigh_m]
        spec.body(f"foot_{side}").pos = [0, 0, -dims.shank_m]
        spec.geom(f"thigh_{side}").fromto = [0, 0, 0, 0, 0, -dims.thigh_m]
        spec.geom(f"thigh_{side}").size = [radius["thigh"], 0, 0]
        spec.geom(f"shank_{side}").fromto = [0, 0, 0, 0, 0, -dims.shank_m]
        spec.geom(f"shank_{side}").size = [radius["shank"], 0, 0]
        spec.site(f"exo_thigh_mount_{side}").pos = [0, sign * (radius["thigh"] + 0.01),
                                                    -0.4 * dims.thigh_m]

        foot_height = 0.35 * dims.ankle_height_m
        spec.geom(f"foot_{side}").pos = [foot_back + dims.foot_length_m / 2, 0,
                                         sole + foot_height]
        spec.geom(f"foot_{side}").size = [dims.foot_length_m / 2, dims.foot_width_m / 2,
                                          foot_height]
        medial = -sign  # toward the midline
        spheres = {
            "heel": (_HEEL_RADIUS * height, foot_back + _HEEL_RADIUS * height, 0.0),
            "mtp_medial": (_MTP_RADIUS * height,
                           foot_back + _MTP_ALONG_FOOT * dims.foot_length_m,
                           medial * _MTP_HALF_SPREAD * dims.foot_width_m),
            "mtp_lateral": (_MTP_RADIUS * height,
                            foot_back + _MTP_ALONG_FOOT * dims.foot_length_m,
                            -medial * _MTP_HALF_SPREAD * dims.foot_width_m),
        }
        for contact, (r, x, y) in spheres.items():
            geom = spec.geom(f"{contact}_{side}")
            geom.size = [r, 0, 0]
            geom.pos = [x, y, sole + r]
        spec.site(f"sole_heel_{side}").pos = [foot_back, 0, sole]
        spec.site(f"sole_toe_{side}").pos = [foot_back + dims.foot_length_m, 0, sole]


def _scaled_inertia(body: mujoco.MjsBody, mass_kg: float) -> None:
    """Sets a body's mass and scales its inertia with it (the shape stays)."""
    body.inertia = np.asarray(body.inertia) * mass_kg / body.mass
    body.mass = mass_kg


def _attach_exo(spec: mujoco.MjSpec, exo: ExoSpec, dims: BodyDimensions) -> None:
    """Attaches the exo parts, sets their masses, and adds motors and encoders."""
    exo_path = ASSETS_DIR / EXO_FILE
    # A child spec is consumed by an attach, so each part comes from a fresh load.
    belt = spec.site("exo_belt_mount").attach_body(_load_spec(exo_path).body("belt"), "exo_", "")
    _scaled_inertia(belt, exo.belt_mass_kg)
    mount = np.asarray(spec.site("exo_belt_mount").pos)
    thigh_radius = _VISUAL_RADIUS["thigh"] * dims.height_m
    for side, sign in (("l", 1), ("r", -1)):
        motor = spec.body(f"exo_motor_{side}")
        # On the hip flexion axis (the pelvis y axis through the hip joint), outside the thigh.
        lateral = dims.hip_width_m / 2 + thigh_radius + _MOTOR_OUTSIDE_THIGH_M
        motor.pos = np.array([0.0, sign * lateral, 0.0]) - mount
        _scaled_inertia(motor, exo.motor_mass_kg)

        link = spec.site(f"exo_thigh_mount_{side}").attach_body(
            _load_spec(exo_path).body("thigh_link"), "exo_", f"_{side}")
        _scaled_inertia(link, exo.thigh_link_mass_kg)
        if sign < 0:  # the template is the left side: mirror through the x-z plane
            for element in (link, spec.geom(f"exo_thigh_link_{side}"),
                            spec.geom(f"exo_cuff_{side}")):
                element.pos = np.asarray(element.pos) * [1, -1, 1]
            link.ipos = np.asarray(link.ipos) * [1, -1, 1]

        joint = spec.joint(f"hip_flexion_{side}")
        joint.armature += exo.armature_kg_m2
        joint.frictionloss = exo.friction_torque_nm
        joint.damping = [exo.damping_nm_s_per_rad, 0, 0]  # (linear, quadratic, cubic) terms
        motor_actuator = spec.add_actuator(
            name=f"exo_hip_flexion_{side}", target=f"hip_flexion_{side}",
            trntype=mujoco.mjtTrn.mjTRN_JOINT)
        motor_actuator.set_to_motor()
        motor_actuator.ctrlrange = [-exo.peak_torque_nm, exo.peak_torque_nm]
        motor_actuator.forcerange = [-exo.peak_torque_nm, exo.peak_torque_nm]
        motor_actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        motor_actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        spec.add_sensor(name=f"exo_encoder_{side}", type=mujoco.mjtSensor.mjSENS_JOINTPOS,
                        objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=f"hip_flexion_{side}")


def build(subject: Subject, exo: ExoSpec | None = None, scene: str = "treadmill",
          ) -> HumanoidModel:
    """The compiled model of `subject`, wearing `exo` (None: no exo), on `scene`.

    Args:
        subject: the person; segments scale from its height, mass and sex.
        exo: the exoskeleton worn, or None for the no-exo model.
        scene: "treadmill" (belt on a driven slide joint, lights) or "none" (the humanoid alone,
            e.g. for inverse dynamics).

    Raises:
        TypeError: `subject` is not a `Subject` or `exo` not an `ExoSpec` (or None).
        ValueError: an unknown `scene`.
    """
    if not isinstance(subject, Subject):
        raise TypeError(f"build(subject={subject!r}): a Subject is needed, e.g. "
                        f"exosim.subject.Subject(height_m=1.75, mass_kg=70.0)")
    if exo is not None and not isinstance(exo, ExoSpec):
        raise TypeError(f"build(exo={exo!r}): an exosim.exo.ExoSpec or None (no exo) is needed")
    if scene not in SCENES:
        raise ValueError(f"scene = {scene!r} is not one of {sorted(SCENES)}")
    spec = _load_spec(ASSETS_DIR / SCENES[scene])
    dims = body_dimensions(subject)
    _scale_humanoid(spec, dims, subject)
    if exo is not None:
        _attach_exo(spec, exo, dims)
    spec.modelname = f"exosim_{subject.label}" + ("_exo" if exo is not None else "")
    return HumanoidModel(spec.compile(), spec, subject, exo, dims, scene)


@dataclass(frozen=True)
class StandingSummary:
    """Measured on the compiled model in its default (upright standing) pose.

    Attributes:
        segments: per segment name, (mass kg, length m) — length is joint to joint (torso:
            lumbar joint to vertex; foot: heel to toe).
        person_mass_kg: the pelvis subtree, exo included when worn.
        standing_height_m: vertex above the lowest point of the feet.
        com_height_m: whole-body centre of mass above the lowest point of the feet.
        exo_mass_kg: mass the exo adds (0 without it).
        exo_peak_torque_nm: motor torque limit, Nm (0 without exo).
    """

    segments: dict[str, tuple[float, float]]
    person_mass_kg: float
    standing_height_m: float
    com_height_m: float
    exo_mass_kg: float
    exo_peak_torque_nm: float


def standing_summary(built: HumanoidModel) -> StandingSummary:
    """Masses, lengths, standing height and CoM height of `built`, measured with MuJoCo."""
    model = built.model
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    sole = min(data.geom(f"{c}_{s}").xpos[2] - model.geom(f"{c}_{s}").size[0]
               for c in FOOT_CONTACTS for s in SIDES)
    dims = built.dims
    lengths = {"pelvis": dims.pelvis_m, "torso": data.site("vertex").xpos[2]
               - data.body("torso").xpos[2], "thigh": dims.thigh_m, "shank": dims.shank_m,
               "foot": dims.foot_length_m}
    segments = {}
    for name in SEGMENTS:
        kind = name.split("_")[0]
        segments[name] = (float(model.body(name).mass[0]), float(lengths[kind]))
    pelvis = model.body("pelvis").id
    return StandingSummary(
        segments=segments,
        person_mass_kg=built.person_mass_kg(),
        standing_height_m=float(data.site("vertex").xpos[2] - sole),
        com_height_m=float(data.subtree_com[pelvis][2] - sole),
        exo_mass_kg=built.exo.total_mass_kg if built.exo else 0.0,
        exo_peak_torque_nm=built.exo.peak_torque_nm if built.exo else 0.0,
    )
