"""Closed-loop physics against independent expectations: the true hip moment against the inverse
dynamics, and the shipped GMF controller's estimate and assistance in the loop."""

import numpy as np
import pytest

from controllers.gmf import DEFAULT_WEIGHTS
from exosim.dynamics import inverse_dynamics
from exosim.exo import ExoSpec
from exosim.gait import reference_gait
from exosim.model import HINGE_JOINTS, HIP_COLUMNS, build
from exosim.protocols import make_protocol
from exosim.sim import SimConfig, simulate
from exosim.subject import DEFAULT_SUBJECT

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
