"""Rerun recordings: the file reads back with every entity, one frame per tick, and right numbers.

The run recorded is made from the reference gait and its inverse dynamics (`reference_result`), so
the expectations are independent of the closed-loop simulation: the pelvis pose is the free joint,
the vertical ground force averages one body weight over whole strides, hip power integrates to the
work of the torque along the hip angle. `exosim record` is run once end to end.
"""

import dataclasses
from collections import defaultdict

import mujoco
import numpy as np
import pytest
import rerun as rr
from scipy.spatial.transform import Rotation

from exosim.cli import main
from exosim.dynamics import inverse_dynamics
from exosim.exo import ExoSpec
from exosim.gait import reference_gait
from exosim.model import HINGE_JOINTS, SIDES, build
from exosim.protocols import make_protocol
from exosim.recording import (
    BELT_MARK_SPACING_M,
    GRF_ARROW_M_PER_BW,
    kinematics,
    record,
    signal_series,
)
from exosim.sim import SimConfig, SimResult
from exosim.trajectory import INDEX

SECONDS = 3.0
ASSIST_FRACTION = 0.3  # the made-up exo supplies this share of the hip moment
ESTIMATE_DELAY_TICKS = 3


def reference_result(built):
    """A SimResult-shaped run: the reference gait replayed, inverse dynamics as the torques."""
    config = SimConfig(seconds=SECONDS, condition="assist-on", controller="oracle")
    trajectory = reference_gait(config.subject,
                                make_protocol("constant", speed_m_s=1.25, duration_s=SECONDS))
    dynamics = inverse_dynamics(build(config.subject, exo=ExoSpec(), scene="none"), trajectory)
    qpos = trajectory.mujoco_state(built.model)[0]
    qpos[:, built.model.joint("belt").qposadr[0]] = (-np.cumsum(trajectory.belt_speed_m_s)
                                                      / trajectory.rate_hz)
    hinges = [INDEX[name] for name in HINGE_JOINTS]
    angles = trajectory.q[:, hinges]
    hips = [HINGE_JOINTS.index(f"hip_flexion_{side}") for side in SIDES]
    hip_nm_per_kg = dynamics.moment_nm_per_kg[:, hips]
    exo_nm = np.clip(ASSIST_FRACTION * dynamics.moment_nm[:, hips], -20.0, 20.0)
    n = len(trajectory)
    return SimResult(
        config=config, status="ok", error="", time_s=trajectory.time_s, qpos=qpos,
        joint_names=HINGE_JOINTS, joint_angle_rad=angles, joint_angle_ref_rad=angles,
        joint_velocity_rad_s=trajectory.qd[:, hinges],
        person_torque_nm=dynamics.moment_nm, exo_command_nm=exo_nm, exo_torque_nm=exo_nm,
        encoder_rad=angles[:, hips], hip_moment_true_nm_per_kg=hip_nm_per_kg,
        hip_moment_est_nm_per_kg=np.roll(hip_nm_per_kg, ESTIMATE_DELAY_TICKS, axis=0),
        grf_n=dynamics.grf_n, support_force_n=np.zeros((n, 3)),
        support_moment_nm=np.zeros((n, 3)), phase=trajectory.phase, stance=trajectory.stance,
        belt_speed_m_s=trajectory.belt_speed_m_s, metrics={"metabolic_proxy_w_per_kg": 1.0},
    ), trajectory


@pytest.fixture(scope="module")
def built():
    return build(SimConfig().subject, exo=ExoSpec())


@pytest.fixture(scope="module")
def run(built):
    return reference_result(built)


@pytest.fixture(scope="module")
def recording(run, built, tmp_path_factory):
    """The recording's temporal chunks: entity path -> record batches, and its reader."""
    path = record(run[0], tmp_path_factory.mktemp("rec") / "run.rrd", built)
    reader = rr.chunk.RrdReader(path)
    chunks = reader.stream().to_chunks()
    temporal, static = defaultdict(list), set()
    for chunk in chunks:
        if chunk.is_static:
            static.add(chunk.entity_path)
        else:
            temporal[chunk.entity_path].append(chunk.to_record_batch())
    return temporal, static, reader


def column(batches, name):
    """A component column over all of an entity's chunks, in time order, as (rows, ...)."""
    rows = [np.asarray(row, dtype=float) for batch in batches
            for row in batch.column(name).to_pylist()]
    times = np.concatenate([batch.column("sim_time").cast("int64").to_numpy()
                            for batch in batches])
    return np.stack(rows)[np.argsort(times, kind="stable")]


def test_every_entity_has_one_frame_per_tick(run, built, recording):
    result, _ = run
    temporal, static, reader = recording
    model = built.model
    bodies = {f"/world/bodies/{model.body(b).name}" for b in range(1, model.nbody)
              if model.body(b).name != "treadmill_belt"}
    assert len(bodies) == 13  # 8 segments, 5 exo parts
    signals = {"/signals/belt_speed_m_s"} | {
        f"/signals/{group}/{side}{kind}" for side in SIDES for group, kinds in (
            ("encoder_rad", [""]), ("gait_phase", [""]),
            ("hip_moment_nm_per_kg", ["/true", "/estimated"]),
            ("exo_torque_nm", ["/commanded", "/applied"]), ("hip_power_w", ["/person", "/exo"]))
        for kind in kinds}
    assert set(temporal) == bodies | signals | {"/world/treadmill/belt_marks", "/world/grf/l",
                                                "/world/grf/r"}
    for entity, batches in temporal.items():
        times = np.concatenate([b.column("sim_time").cast("int64").to_numpy() for b in batches])
        np.testing.assert_array_equal(np.sort(times), np.round(result.time_s * 1e9),
                                      err_msg=entity)
    geoms = {f"/world/bodies/{model.body(model.geom_bodyid[g]).name}/{model.geom(g).name}"
             for g in range(model.ngeom) if model.geom(g).name != "belt"}
    assert geoms | {"/world/treadmill/belt", "/run/summary"} <= static
    assert reader.blueprints(), "no blueprint in the recording"


def test_a_run_without_an_estimate_records_no_estimate(run, tmp_path):
    result = dataclasses.replace(run[0], hip_moment_est_nm_per_kg=None)
    path = record(result, tmp_path / "plain.rrd")  # the model built from the config
    entities = {c.entity_path for c in rr.chunk.RrdReader(path).stream().to_chunks()}
    assert {"/signals/hip_moment_nm_per_kg/l/true", "/world/bodies/exo_motor_l"} <= entities
    assert not any(e.endswith("/estimated") for e in entities)


def test_a_no_exo_run_records_no_exo_parts(run, tmp_path):
    config = dataclasses.replace(run[0].config, condition="no-exo")
    path = record(dataclasses.replace(run[0], config=config), tmp_path / "no_exo.rrd")
    entities = {c.entity_path for c in rr.chunk.RrdReader(path).stream().to_chunks()}
    assert "/world/bodies/thigh_l/thigh_l" in entities
    assert not any(e.startswith("/world/bodies/exo_") for e in entities)


def test_pelvis_pose_is_the_free_joint(run, recording):
    result, _ = run
    pelvis = recording[0]["/world/bodies/pelvis"]
    np.testing.assert_allclose(column(pelvis, "Transform3D:translation")[:, 0],
                               result.qpos[:, 0:3], atol=1e-6)
    quaternion = column(pelvis, "Transform3D:quaternion")[:, 0]  # (x, y, z, w)
    np.testing.assert_allclose(quaternion, result.qpos[:, [4, 5, 6, 3]], atol=1e-6)


def test_body_pose_and_local_geom_pose_give_mujocos_geom_pose(run, built):
    model, data = built.model, mujoco.MjData(built.model)
    frame = 137
    qpos = run[0].qpos[frame:frame + 1]
    bodies = np.arange(model.nbody)
    position, quaternion, _ = kinematics(model, qpos, bodies, np.array([], dtype=int))
    data.qpos[:] = qpos[0]
    mujoco.mj_kinematics(model, data)
    for name in ("thigh_l", "foot_r", "exo_motor_l", "exo_cuff_r", "head"):
        geom = model.geom(name)
        body = geom.bodyid[0]
        rotation = Rotation.from_quat(quaternion[0, body])  # scalar-last, as Rerun
        np.testing.assert_allclose(position[0, body] + rotation.apply(geom.pos),
                                   data.geom(name).xpos, atol=1e-9, err_msg=name)
        local = Rotation.from_quat(geom.quat[[1, 2, 3, 0]])
        np.testing.assert_allclose((rotation * local).as_matrix().ravel(),
                                   data.geom(name).xmat, atol=1e-9, err_msg=name)


def test_grf_arrows_average_one_body_weight(run, built, recording):
    result, _ = run
    vertical = sum(column(recording[0][f"/world/grf/{side}"], "Arrows3D:vectors")[:, 0, 2]
                   for side in SIDES) / GRF_ARROW_M_PER_BW  # (N,) BW
    # Whole strides only: the body's mean vertical acceleration over a stride is zero.
    strikes = np.flatnonzero(np.diff(result.phase[:, 0]) < -0.5) + 1
    assert len(strikes) >= 2
    worn = built.person_mass_kg() / run[0].config.subject.mass_kg  # the exo's weight is carried
    mean = vertical[strikes[0]:strikes[-1]].mean()  # in the subject's weights
    assert mean == pytest.approx(worn, abs=0.02)
    assert vertical.max() / worn == pytest.approx(1.2, abs=0.15)  # the first peak, 1.0-1.3 BW


def test_hip_power_integrates_to_the_work_done_along_the_hip_angle(run):
    result, _ = run
    powers = {s.path: s.values for s in signal_series(result)}
    for k, side in enumerate(SIDES):
        hip = HINGE_JOINTS.index(f"hip_flexion_{side}")
        angle = result.joint_angle_rad[:, hip]
        torques = {"person": result.person_torque_nm[:, hip], "exo": result.exo_torque_nm[:, k]}
        for who, torque in torques.items():
            # Work over each tick: the integral of power in time, and of torque over the angle.
            power = powers[f"signals/hip_power_w/{side}/{who}"]
            in_time = 0.5 * (power[1:] + power[:-1]) * np.diff(result.time_s)
            along_angle = 0.5 * (torque[1:] + torque[:-1]) * np.diff(angle)
            assert np.sum(np.abs(in_time)) > 1.0  # J: the hip does work
            np.testing.assert_allclose(np.cumsum(in_time), np.cumsum(along_angle),
                                       atol=0.01 * np.sum(np.abs(in_time)), err_msg=who)


def test_belt_marks_travel_at_belt_speed(run, recording):
    result, _ = run
    x = column(recording[0]["/world/treadmill/belt_marks"], "Boxes3D:centers")[:, :, 0]
    step = np.diff(x, axis=0)  # (N - 1, K), m per tick
    unwrapped = step[np.abs(step) < BELT_MARK_SPACING_M]  # marks not jumping back to the front
    dt = np.diff(result.time_s)[0]
    np.testing.assert_allclose(unwrapped, -result.belt_speed_m_s[0] * dt, rtol=1e-4)


@pytest.mark.parametrize(("name", "message"), [
    ("run.txt", "must end in .rrd"),
    ("file/run.rrd", "is a file, not a folder"),
    ("folder.rrd", "is a folder"),
])
def test_bad_output_path_is_refused(run, built, tmp_path, name, message):
    (tmp_path / "folder.rrd").mkdir()
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match=message):
        record(run[0], tmp_path / name, built)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "folder.rrd"]


def test_positions_of_another_model_are_refused(run, tmp_path):
    bare = build(SimConfig().subject, exo=ExoSpec(), scene="none")
    with pytest.raises(ValueError, match=r"result.qpos has shape \(300, 23\)"):
        record(run[0], tmp_path / "run.rrd", bare)


def test_exosim_record_simulates_and_records_one_frame_per_tick(tmp_path, capsys):
    out = tmp_path / "run.rrd"
    main(["record", "--seconds", "2.5", "--controller", "oracle", "--out", str(out)])
    assert f"wrote {out}" in capsys.readouterr().out
    pelvis = [c for c in rr.chunk.RrdReader(out).stream().to_chunks()
              if c.entity_path == "/world/bodies/pelvis" and not c.is_static]
    assert sum(c.num_rows for c in pelvis) == 249  # 250 samples at 100 Hz bound 249 ticks


def test_exosim_record_refuses_a_bad_name_before_simulating(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["record", "--out", str(tmp_path / "run.txt")])
    assert exit_info.value.code == 2
    assert "must end in .rrd" in capsys.readouterr().err
