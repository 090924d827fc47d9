"""Rerun recordings of a simulated run: the humanoid and exo in 3-D, the feet's forces, the signals.

`record(result, path)` writes one `.rrd` file (rerun-sdk 0.41) that the Rerun viewer opens
on a ready layout (`blueprint`); no viewer or network is needed to write it. Every frame is a
control tick of the `SimResult`, on the `sim_time` timeline (a duration, s). Entity paths:

| path | what | logged |
|---|---|---|
| `world/bodies/<body>` | body pose in the world frame (`mj_kinematics` of `qpos`) | per tick |
| `world/bodies/<body>/<geom>` | the geom's shape and pose in its body's frame | once |
| `world/treadmill/belt` | the visible deck of the belt | once |
| `world/treadmill/belt_marks` | cross marks moving with the belt | per tick |
| `world/grf/<side>` | ground force on the foot, from the sole's middle, 0.5 m/BW | per tick |
| `signals/encoder_rad/<side>` | encoder hip flexion angle, rad | per tick |
| `signals/hip_moment_nm_per_kg/<side>/{true,estimated}` | hip flexion moment, Nm/kg | per tick |
| `signals/exo_torque_nm/<side>/{commanded,applied}` | assistance torque, Nm | per tick |
| `signals/hip_power_w/<side>/{person,exo}` | hip flexion power, W | per tick |
| `signals/gait_phase/<side>` | reference gait phase, cycles | per tick |
| `signals/belt_speed_m_s` | belt speed, m/s | per tick |
| `run/summary` | the run's configuration and metrics (Markdown) | once |

Sides are `l` and `r`; `estimated` is absent when the controller gives no estimate. BW is the
subject's weight, as in `exosim.sim`'s metrics. Hip power is the person's or the exo's hip flexion
torque times the joint's angular velocity.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from exosim.files import check_outputs, write_bytes_atomic
from exosim.metabolics import joint_power
from exosim.model import HIP_FLEXION_JOINTS, SIDES, HumanoidModel, build
from exosim.sim import SimResult

TIMELINE = "sim_time"
WORLD = "world"
BODIES = f"{WORLD}/bodies"
TREADMILL = f"{WORLD}/treadmill"
GRF = f"{WORLD}/grf"
SIGNALS = "signals"
SUMMARY = "run/summary"
SUFFIX = ".rrd"

GRF_ARROW_M_PER_BW = 0.5  # arrow length of a force of one body weight, m
BELT_MARK_SPACING_M = 0.2  # distance between the cross marks on the belt, m
# Names in assets/mjcf/treadmill.xml: the belt's body and slide joint, and the frame whose length
# is the deck shown (the belt itself is 4 km long, so that no protocol runs off its end).
_BELT_BODY, _BELT_JOINT, _DECK_GEOM = "treadmill_belt", "belt", "treadmill_frame"
_BELT_RGBA = (40, 40, 40, 255)
_MARK_RGBA = (200, 200, 200, 255)
_MARK_HALF_SIZE_M = (0.005, 0.38, 0.011)  # across the belt, just above its surface

_SIDE_NAMES = {"l": "left", "r": "right"}
_SIDE_RGBA = {"l": (31, 119, 180, 255), "r": (214, 39, 40, 255)}
_KIND_RGBA = {"true": (60, 60, 60, 255), "estimated": (255, 127, 14, 255),
              "commanded": (148, 103, 189, 255), "applied": (44, 160, 44, 255),
              "person": (140, 86, 75, 255), "exo": (23, 190, 207, 255)}
_PLOT_WINDOW_S = (-4.0, 1.0)  # plots show this window around the time cursor, s


@dataclass(frozen=True, eq=False)
class Series:
    """One plotted signal: entity path, legend name, line colour (RGBA 0-255), (N,) values."""

    path: str
    name: str
    rgba: tuple[int, int, int, int]
    values: np.ndarray


def signal_series(result: SimResult) -> list[Series]:
    """Every time series of the recording (the `signals/...` rows of the module table)."""
    hips = [result.joint_names.index(joint) for joint in HIP_FLEXION_JOINTS]
    hip_rate = result.joint_velocity_rad_s[:, hips]  # (N, 2) rad/s
    power = {"person": joint_power(result.person_torque_nm[:, hips], hip_rate),
             "exo": joint_power(result.exo_torque_nm, hip_rate)}
    moment = {"true": result.hip_moment_true_nm_per_kg}
    if result.hip_moment_est_nm_per_kg is not None:
        moment["estimated"] = result.hip_moment_est_nm_per_kg
    torque = {"commanded": result.exo_command_nm, "applied": result.exo_torque_nm}

    series = []
    for k, side in enumerate(SIDES):
        name, rgba = _SIDE_NAMES[side], _SIDE_RGBA[side]
        series += [Series(f"{SIGNALS}/encoder_rad/{side}", name, rgba, result.encoder_rad[:, k]),
                   Series(f"{SIGNALS}/gait_phase/{side}", name, rgba, result.phase[:, k])]
        for group, by_kind in (("hip_moment_nm_per_kg", moment), ("exo_torque_nm", torque),
                               ("hip_power_w", power)):
            series += [Series(f"{SIGNALS}/{group}/{side}/{kind}", f"{name} {kind}",
                              _KIND_RGBA[kind], values[:, k])
                       for kind, values in by_kind.items()]
    series.append(Series(f"{SIGNALS}/belt_speed_m_s", "belt speed", _KIND_RGBA["true"],
                         result.belt_speed_m_s))
    return series


def kinematics(model: mujoco.MjModel, qpos: np.ndarray, bodies: np.ndarray, sites: np.ndarray,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World poses along `qpos` (N, nq) from `mj_kinematics`, one call per frame.

    Returns: body positions (N, B, 3), m; body orientations (N, B, 4) as unit quaternions
        (x, y, z, w), Rerun's order; site positions (N, S, 3), m.
    """
    data = mujoco.MjData(model)
    n = len(qpos)
    body_pos, body_quat = np.empty((n, len(bodies), 3)), np.empty((n, len(bodies), 4))
    site_pos = np.empty((n, len(sites), 3))
    for i, frame in enumerate(qpos):
        data.qpos[:] = frame
        mujoco.mj_kinematics(model, data)
        body_pos[i], body_quat[i], site_pos[i] = (data.xpos[bodies], data.xquat[bodies],
                                                  data.site_xpos[sites])
    return body_pos, body_quat[..., [1, 2, 3, 0]], site_pos


def _geom_shape(model: mujoco.MjModel, geom: int) -> rr.AsComponents:
    """The geom's shape in its own frame (MuJoCo sizes: radius, half-length; half-sizes)."""
    size, kind = model.geom_size[geom], model.geom_type[geom]
    rgba = np.round(model.geom_rgba[geom] * 255).astype(np.uint8)
    style = {"colors": [rgba], "fill_mode": "solid"}
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[np.full(3, size[0])], **style)
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], **style)
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:  # Rerun's capsule runs from its origin along +z
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]],
                             translations=[[0, 0, -size[1]]], **style)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], **style)
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], **style)
    raise ValueError(f"geom {model.geom(geom).name!r} is a {mujoco.mjtGeom(kind).name}; a "
                     f"recording draws spheres, ellipsoids, capsules, cylinders and boxes")


def _log_geometry(rec: rr.RecordingStream, model: mujoco.MjModel, skip_body: int) -> None:
    """Every geom once, in its body's frame, except those of body `skip_body`."""
    for geom in range(model.ngeom):
        body = model.geom_bodyid[geom]
        if body == skip_body:
            continue
        path = f"{BODIES}/{model.body(body).name}/{model.geom(geom).name or f'geom_{geom}'}"
        local = rr.Transform3D(translation=model.geom_pos[geom],
                               quaternion=model.geom_quat[geom][[1, 2, 3, 0]])
        rec.log(path, local, _geom_shape(model, geom), static=True)


def _log_belt(rec: rr.RecordingStream, model: mujoco.MjModel, qpos: np.ndarray,
              time: rr.TimeColumn) -> None:
    """The belt's deck once, and cross marks that travel with the belt's slide joint."""
    deck = model.geom(_DECK_GEOM)
    belt = model.geom(model.body(_BELT_BODY).geomadr[0])
    half_length, middle = deck.size[0], deck.pos[0]
    _, y, z = belt.pos
    rec.log(f"{TREADMILL}/belt", rr.Boxes3D(
        centers=[[middle, y, z]], half_sizes=[[half_length, *belt.size[1:]]],
        colors=[_BELT_RGBA], fill_mode="solid"), static=True)
    starts = np.arange(-half_length, half_length, BELT_MARK_SPACING_M)  # (K,)
    travel = qpos[:, model.joint(_BELT_JOINT).qposadr[0]]  # (N,) belt displacement along x, m
    x = (starts[None, :] + travel[:, None] + half_length) % (2 * half_length) - half_length
    centers = np.stack(np.broadcast_arrays(middle + x, y, z + belt.size[2]), -1)  # (N, K, 3)
    rec.log(f"{TREADMILL}/belt_marks", rr.Boxes3D.from_fields(
        half_sizes=np.tile(_MARK_HALF_SIZE_M, (len(starts), 1)), colors=[_MARK_RGBA],
        fill_mode="solid"), static=True)
    rec.send_columns(f"{TREADMILL}/belt_marks", indexes=[time],
                     columns=rr.Boxes3D.columns(centers=centers.reshape(-1, 3)).partition(
                         np.full(len(qpos), len(starts))))


def _summary(result: SimResult) -> str:
    """The run's configuration and metrics as Markdown."""
    config = result.config
    rows = [("subject", config.subject.label), ("status", result.status)]
    if result.error:
        rows.append(("error", result.error))
    rows += [(f.name, str(getattr(config, f.name))) for f in fields(config)
             if f.name not in ("subject", "exo")]
    rows += [(name, f"{value:.4g}") for name, value in result.metrics.items()]
    return "| quantity | value |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)


def blueprint(result: SimResult) -> rrb.Blueprint:
    """The viewer's layout: the 3-D scene and summary beside the plots, which follow the cursor."""
    window = rrb.VisibleTimeRange(TIMELINE,
                                  start=rrb.TimeRangeBoundary.cursor_relative(
                                      seconds=_PLOT_WINDOW_S[0]),
                                  end=rrb.TimeRangeBoundary.cursor_relative(
                                      seconds=_PLOT_WINDOW_S[1]))

    def plot(group: str, name: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin=f"{SIGNALS}/{group}", name=name, time_ranges=window)

    moment = ("estimated vs inverse dynamics" if result.hip_moment_est_nm_per_kg is not None
              else "inverse dynamics")
    plots = [plot("encoder_rad", "encoder hip angle, rad"),
             *(plot(f"hip_moment_nm_per_kg/{side}",
                    f"{_SIDE_NAMES[side]} hip moment, Nm/kg: {moment}") for side in SIDES),
             plot("exo_torque_nm", "assistance torque, Nm"),
             plot("hip_power_w", "hip power, person and exo, W"),
             plot("gait_phase", "gait phase, cycles"),
             plot("belt_speed_m_s", "belt speed, m/s")]
    scene = rrb.Spatial3DView(origin=WORLD, name="treadmill", eye_controls=rrb.EyeControls3D(
        position=(1.6, 2.6, 1.4), look_target=(0.0, 0.0, 0.8), eye_up=(0.0, 0.0, 1.0)))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(scene, rrb.TextDocumentView(origin=SUMMARY, name="run"),
                                    row_shares=[4, 1]),
                       rrb.Grid(*plots), column_shares=[2, 3]),
        collapse_panels=True)


def check_path(path: str | Path) -> None:
    """Raises ValueError unless `path` can take a recording: a `.rrd` name that
    `exosim.files.check_outputs` accepts (checked before a run, so that a bad name fails at
    once; missing folders are created)."""
    path = Path(path)
    if path.suffix != SUFFIX:
        raise ValueError(f"recording path {path} must end in {SUFFIX}")
    check_outputs(files={"recording path": path})


def record(result: SimResult, path: str | Path, built: HumanoidModel | None = None) -> Path:
    """Writes `result` as a Rerun recording at `path` (atomically) and returns the path.

    Args:
        result: the run; each of its N ticks becomes a frame on the `sim_time` timeline.
        path: the `.rrd` file to write (missing folders are created); an existing file is
            replaced.
        built: the model whose positions `result.qpos` holds; by default the one `exosim.sim`
            simulates: the subject on the treadmill, wearing the exo unless the condition is
            no-exo.

    Raises:
        ValueError: `path` does not end in `.rrd`, is a folder or cannot be written;
            `result` has fewer than 2 ticks or positions of another model. Nothing is written.
    """
    path = Path(path)
    check_path(path)
    config = result.config
    if built is None:
        built = build(config.subject, exo=config.exo if config.wears_exo else None)
    n, nq = len(result.time_s), built.model.nq
    if n < 2:
        raise ValueError(f"the result has {n} tick(s); a recording needs at least 2")
    if result.qpos.shape != (n, nq):
        raise ValueError(f"result.qpos has shape {result.qpos.shape} but the model "
                         f"{built.spec.modelname!r} needs ({n}, {nq}): pass the model the run "
                         f"simulated (with or without the exo)")

    # Rounded to whole nanoseconds, Rerun's resolution (it would truncate 2.01 s to 2.009999999 s).
    time = rr.TimeColumn(TIMELINE, duration=np.round(result.time_s * 1e9).astype("timedelta64[ns]"))
    rec = rr.RecordingStream("exosim")
    memory = rec.memory_recording()
    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(SUMMARY, rr.TextDocument(_summary(result), media_type=rr.MediaType.MARKDOWN),
            static=True)
    _log_scene(rec, result, built.model, time)
    for series in signal_series(result):
        rec.log(series.path, rr.SeriesLines(names=[series.name], colors=[series.rgba]),
                static=True)
        rec.send_columns(series.path, indexes=[time],
                         columns=rr.Scalars.columns(scalars=series.values))
    rec.send_blueprint(blueprint(result))
    write_bytes_atomic(path, memory.drain_as_bytes())
    return path


def _log_scene(rec: rr.RecordingStream, result: SimResult, model: mujoco.MjModel,
               time: rr.TimeColumn) -> None:
    """The 3-D part: geometry once, body poses, the belt and the feet's forces per tick."""
    belt = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, _BELT_BODY)  # -1: no treadmill
    bodies = np.array([b for b in range(1, model.nbody) if b != belt])  # the world is fixed
    soles = np.array([model.site(f"sole_{end}_{side}").id for side in SIDES
                      for end in ("heel", "toe")])
    body_pos, body_quat, sole_pos = kinematics(model, result.qpos, bodies, soles)
    _log_geometry(rec, model, skip_body=belt)
    for j, body in enumerate(bodies):
        rec.send_columns(f"{BODIES}/{model.body(body).name}", indexes=[time],
                         columns=rr.Transform3D.columns(translation=body_pos[:, j],
                                                        quaternion=body_quat[:, j]))
    if belt >= 0:
        _log_belt(rec, model, result.qpos, time)

    body_weight_n = result.config.subject.mass_kg * -model.opt.gravity[2]
    middles = sole_pos.reshape(len(sole_pos), len(SIDES), 2, 3).mean(axis=2)  # (N, 2, 3)
    for k, side in enumerate(SIDES):
        entity = f"{GRF}/{side}"
        rec.log(entity, rr.Arrows3D.from_fields(colors=[_SIDE_RGBA[side]], radii=[0.01]),
                static=True)
        vectors = result.grf_n[:, k] / body_weight_n * GRF_ARROW_M_PER_BW
        rec.send_columns(entity, indexes=[time],
                         columns=rr.Arrows3D.columns(origins=middles[:, k], vectors=vectors))
