"""Closed-loop physics against independent expectations: the true hip moment against the inverse
dynamics, and the shipped GMF controller's estimate and assistance in the loop."""

import itertools

import mujoco
import numpy as np
import pytest

from controllers.gmf import DEFAULT_WEIGHTS
from exosim.dynamics import inverse_dynamics
from exosim.exo import ExoSpec
from exosim.gait import reference_gait
from exosim.metabolics import PROXY_JOINTS, metabolic_proxies
from exosim.model import HINGE_JOINTS, HIP_COLUMNS, G, build
from exosim.protocols import make_protocol
from exosim.sim import SimConfig, Simulation, simulate
from exosim.subject import DEFAULT_SUBJECT
from exosim.trajectory import INDEX

SECONDS = 6.0
SETTLE_S = 1.0
_HIPS = list(HIP_COLUMNS)


def _config(condition: str, **overrides) -> SimConfig:
    return SimConfig(condition=condition, seconds=SECONDS, settle_s=SETTLE_S, **overrides)


class _Recorder:
    """Zero torque; keeps every sample it is handed (Controller protocol)."""

    def reset(self, subject, dt):
        self.samples = []

    def step(self, sample):
        self.samples.append(sample)
        return np.zeros(2)


@pytest.fixture(scope="module")
def assist_off(family):
    return simulate(_config("assist-off"), family=family)


def test_true_hip_moment_is_the_inverse_dynamics_per_kg(family):
    """What the controller is handed as the true hip moment is the inverse dynamics' hip
    flexion moment of the reference on the worn model (person + exo), per kg of the person:
    computed here from the protocol, not from the simulation's own arrays."""
    recorder = _Recorder()
    result = simulate(_config("assist-on", controller="oracle"), controller=recorder,
                      family=family)
    assert result.status == "ok", result.error
    trajectory = reference_gait(DEFAULT_SUBJECT, make_protocol("constant", speed_m_s=1.25,
                                                               duration_s=SECONDS),
                                rate_hz=100.0, family=family)
    moments = inverse_dynamics(build(DEFAULT_SUBJECT, exo=ExoSpec(), scene="none"), trajectory)
    expected = moments.moment_nm[:, [HINGE_JOINTS.index(f"hip_flexion_{s}") for s in "lr"]] \
        / DEFAULT_SUBJECT.mass_kg  # (T, 2) Nm/kg
    seen = np.array([s.hip_moment_true_nm_per_kg for s in recorder.samples])
    times = np.array([s.time_s for s in recorder.samples])
    np.testing.assert_allclose(times, trajectory.time_s[:len(times)], rtol=0, atol=1e-12)
    np.testing.assert_allclose(seen, expected[:len(seen)], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(result.hip_moment_true_nm_per_kg, seen)


def test_true_hip_moment_has_walking_magnitude_and_sign(assist_off):
    """Flexion positive, Nm/kg (Winter 2009, 1.25 m/s): an extension moment of 0.3-1.3 Nm/kg in
    loading response (the first 15 % of the stride) and a flexion peak of 0.3-1.2 Nm/kg at
    40-65 % (pre-swing)."""
    moment, phase = assist_off.hip_moment_true_nm_per_kg, assist_off.phase
    for side in range(2):
        early = moment[phase[:, side] < 0.15, side]
        late = moment[(phase[:, side] > 0.40) & (phase[:, side] < 0.65), side]
        assert -1.3 < early.min() < -0.3
        assert 0.3 < late.max() < 1.2
        assert moment[:, side].max() == late.max()  # the largest flexion moment is in pre-swing


@pytest.mark.parametrize("condition", ["no-exo", "assist-off"])
def test_person_hip_torque_carries_the_true_moment(family, assist_off, condition):
    """The person's hip torque is the inverse-dynamics feed-forward plus PD feedback on tracking
    errors of a few tenths of a degree (10 Nm/rad per kg × 0.005 rad = 0.05 Nm/kg), so per kg it
    follows the true moment within 0.1 Nm/kg RMS (the exo pushes nothing here)."""
    result = assist_off if condition == "assist-off" else simulate(_config(condition),
                                                                   family=family)
    keep = result.time_s >= SETTLE_S
    person = result.person_torque_nm[keep][:, _HIPS] / DEFAULT_SUBJECT.mass_kg
    true = result.hip_moment_true_nm_per_kg[keep]
    assert np.sqrt(np.mean((person - true) ** 2)) < 0.1
    for side in range(2):
        assert np.corrcoef(person[:, side], true[:, side])[0, 1] > 0.98


@pytest.fixture(scope="module")
def gmf_runs(family, assist_off):
    """The GMF controller with the shipped weights at the study's k = 0.15, delta 0 and 0.3 s."""
    assert DEFAULT_WEIGHTS.is_file()
    return {delay: simulate(_config("assist-on", controller="gmf",
                                    controller_params=(("delay_s", delay),)), family=family)
            for delay in (0.0, 0.3)}


def test_gmf_estimate_tracks_the_true_moment_in_the_loop(gmf_runs):
    """The shipped weights reach RMSE 0.23 Nm/kg and r = 0.94 on this person's reference walk
    offline (docs/training.md, `exosim estimate`); in the loop the encoder sees the same motion,
    so within 0.30 Nm/kg and r > 0.9. A zero estimate has the RMSE of the moment itself
    (0.41 Nm/kg), a sign flip about twice that, an estimate in Nm instead of Nm/kg ~67 times."""
    result = gmf_runs[0.3]
    assert result.status == "ok", result.error
    keep = result.time_s >= SETTLE_S
    true, estimate = result.hip_moment_true_nm_per_kg[keep], result.hip_moment_est_nm_per_kg[keep]
    assert np.isfinite(estimate).all()
    rmse = np.sqrt(np.mean((estimate - true) ** 2))
    assert rmse == pytest.approx(result.metrics["moment_rmse_nm_per_kg"])
    assert rmse < 0.30 < np.sqrt(np.mean(true ** 2))
    for side in range(2):
        assert np.corrcoef(estimate[:, side], true[:, side])[0, 1] > 0.9


@pytest.mark.parametrize("delay", [0.0, 0.3])
def test_gmf_assistance_lowers_the_person_hip_positive_work(gmf_runs, assist_off, delay):
    """With full adaptation the motion is assist-off's and the person's hip power is the total
    minus the exo's, so the person's hip positive work falls by at most the exo's positive work
    (max(0, a) − max(0, a − b) <= max(0, b)); assistance in phase with the moment makes the fall
    real (> 0)."""
    on, off = gmf_runs[delay].metrics, assist_off.metrics
    key = "hip_positive_work_j_per_kg_per_stride"
    saved = off[key] - on[key]  # J/kg per stride, both hips
    exo_positive = on["exo_positive_work_j_per_stride"] / DEFAULT_SUBJECT.mass_kg
    assert 0.0 < saved <= exo_positive * 1.02  # 2 %: the motions differ by < 0.05°
    assert on["metabolic_proxy_w_per_kg"] < off["metabolic_proxy_w_per_kg"]


# --- ground force, proxy, the exo's passive torque, the walking gate ---------------------------

def _stride_profile(force_bw: np.ndarray, stance: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """Mean over the left leg's full strides after SETTLE_S of `force_bw` (T,), on 101 points."""
    strikes = np.flatnonzero(stance & ~np.roll(stance, 1))
    strikes = strikes[time_s[strikes] >= SETTLE_S]
    grid = np.linspace(0.0, 1.0, 101)
    return np.mean([np.interp(grid, np.linspace(0.0, 1.0, b - a), force_bw[a:b])
                    for a, b in itertools.pairwise(strikes)], axis=0)


@pytest.fixture(scope="module")
def no_exo(family):
    return simulate(_config("no-exo"), family=family)


def test_contact_ground_force_has_the_shape_of_walking(no_exo, family):
    """Vertical contact force of the left foot over a stride, BW, against the inverse dynamics'
    on the same reference and Winter's adults at 1.25 m/s (peaks ~1.1, valley 0.7-0.8, stance
    ~60 %). Mid-stance valley and push-off peak follow the ID; the loading peak is an impact:
    the heel meets the belt about 8 % of the stride after the reference's heel strike and takes
    the ID's gradual loading at once (docs/validation.md), so it is bounded at 2 BW, not 1.4."""
    weight = DEFAULT_SUBJECT.mass_kg * G
    sim = _stride_profile(no_exo.grf_n[:, 0, 2] / weight, no_exo.stance[:, 0], no_exo.time_s)
    trajectory = reference_gait(DEFAULT_SUBJECT, make_protocol("constant", speed_m_s=1.25,
                                                               duration_s=SECONDS),
                                rate_hz=100.0, family=family)
    moments = inverse_dynamics(build(DEFAULT_SUBJECT, scene="none"), trajectory)
    ident = _stride_profile(moments.grf_n[:, 0, 2] / weight, trajectory.stance[:, 0],
                            trajectory.time_s)
    loading, mid, push = slice(0, 20), slice(20, 40), slice(40, 60)  # % of the stride
    assert 0.6 < sim[mid].min() < 0.9 and abs(sim[mid].min() - ident[mid].min()) < 0.15
    assert 1.0 < sim[push].max() < 1.35 and abs(sim[push].max() - ident[push].max()) < 0.15
    assert ident[loading].max() < sim[loading].max() < 2.0
    assert ident.max() < 1.4  # the ID's own forces are walking's
    stance_share = np.mean(sim > 0.02)
    assert 0.5 <= stance_share <= np.mean(ident > 0.02) + 0.02


def test_person_proxy_is_the_inverse_dynamics_joint_work(no_exo, family):
    """The no-exo proxy (positive power of the sagittal hips, knees, ankles) is the ID's of the
    same reference within 10 %: the tracking adds PD torques of a few hundredths of a Nm/kg, the
    contact's impact (above) moves work between stance phases."""
    sim = Simulation(_config("no-exo"), family)
    keep = no_exo.time_s >= SETTLE_S
    traj, n = sim.trajectory, len(no_exo.time_s)
    columns = [HINGE_JOINTS.index(j) for j in PROXY_JOINTS]
    strikes = traj.time_s[:n][keep][traj.heel_strikes()[:n][keep][:, 0]]
    ident = metabolic_proxies(traj.time_s[:n][keep], sim.moments.moment_nm[:n][keep][:, columns],
                              traj.qd[:n][keep][:, [INDEX[j] for j in PROXY_JOINTS]],
                              DEFAULT_SUBJECT.mass_kg, strikes, PROXY_JOINTS)
    ratio = no_exo.metrics["metabolic_proxy_w_per_kg"] / ident.metabolic_proxy_w_per_kg
    assert 0.9 < ratio < 1.1


def test_assist_off_overhead_is_the_exo_dissipation_and_mass(no_exo, assist_off):
    """Assist-off costs more than no-exo by at most the power the exo's damping and friction
    dissipate (b·v² + f·|v| on the logged hip velocities, from the ExoSpec) plus the share of
    the person's work its mass adds (m_exo / m × the no-exo proxy), and by more than nothing."""
    exo = ExoSpec()
    keep = assist_off.time_s >= SETTLE_S
    velocity = assist_off.joint_velocity_rad_s[keep][:, _HIPS]
    dissipated = np.mean(np.sum(exo.damping_nm_s_per_rad * velocity**2
                                + exo.friction_torque_nm * np.abs(velocity), axis=1))
    proxy = no_exo.metrics["metabolic_proxy_w_per_kg"]
    overhead = assist_off.metrics["metabolic_proxy_w_per_kg"] - proxy
    mass = DEFAULT_SUBJECT.mass_kg
    assert 0.0 < overhead <= dissipated / mass + exo.total_mass_kg / mass * proxy


def test_exo_passive_torque_is_the_exospec(family):
    """Unpowered, the hip joints feel the ExoSpec's damping (−b·v), Coulomb friction (±f,
    opposing the motion while it slides) and the rotor's reflected inertia."""
    exo = ExoSpec()
    simulation = Simulation(SimConfig(condition="assist-off", seconds=3.0, settle_s=SETTLE_S),
                            family)
    simulation.reset()
    model, data = simulation.model, simulation.data
    dofs = [model.joint(f"hip_flexion_{s}").dofadr[0] for s in "lr"]
    np.testing.assert_allclose(model.dof_armature[dofs], exo.armature_kg_m2)
    damping_error, friction = [], []
    while not simulation.done:
        simulation.advance(np.zeros(2))
        velocity = data.qvel[dofs]
        damping_error.append(data.qfrc_passive[dofs] + exo.damping_nm_s_per_rad * velocity)
        for row in np.flatnonzero(data.efc_type == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF):
            if data.efc_id[row] in dofs and abs(velocity[dofs.index(data.efc_id[row])]) > 0.05:
                friction.append(data.efc_force[row]
                                * np.sign(velocity[dofs.index(data.efc_id[row])]))
    assert np.abs(damping_error).max() < 0.01  # Nm: the velocity moves within the step
    assert np.abs(friction).max() <= exo.friction_torque_nm + 1e-9
    assert np.median(friction) == pytest.approx(-exo.friction_torque_nm, abs=0.01)


def test_walking_gate_keeps_assistance_off_while_standing():
    """Start-stop: over the first 5 s stand the oracle commands nothing (the walking gate), and
    it assists once the belt has brought the person to walking."""
    result = simulate(SimConfig(condition="assist-on", controller="oracle",
                                protocol="start-stop", seconds=4.0, settle_s=1.0))
    standing = result.time_s < 5.0
    assert np.all(np.abs(result.belt_speed_m_s[standing]) < 0.01)
    assert not result.exo_command_nm[standing].any()
    walking = (result.time_s > 7.0) & (result.time_s < 8.0)
    assert np.abs(result.exo_command_nm[walking]).max() > 3.0
