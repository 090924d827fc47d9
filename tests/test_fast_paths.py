"""The fast paths equal their references: the cycle fit's banded step and a dense solve,
inverse dynamics' MuJoCo pass and `mj_inverse`, the control loop's float filters and
`exosim.sensors`, the fused GRU step and torch.nn.GRU's equations, the decoders' linear pieces
and the networks, the walking detector's queues and its window, the safety layer's clip and
min/max and its one-clip rate limit and the clip chain, the gait-phase controller's float tick
and its vectorised equations; the vectorised stance bookkeeping against cases counted by
hand."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import scipy.sparse
from scipy.signal import lfilter

from controllers.gru_numpy import Decoder, GRUEstimator, piecewise_linear
from controllers.phase import (
    A_MIN_RAD,
    ETA,
    NU_OMEGA,
    NU_PHI,
    AdaptiveOscillator,
    GaitPhaseController,
)
from controllers.safety import WALKING_OFF_RAD, WALKING_ON_RAD, WalkingDetector, _limited, clip
from controllers.weights import MIRROR, BodyRange, expected_shapes, load_weights, save_weights
from exosim.cycle_fit import N_KNOTS, _NormalEquations
from exosim.dynamics import (
    _bounded_least_norm,
    _id_model,
    _inverse_pass,
    load_shares,
    stance_progress,
)
from exosim.exo import ExoSpec
from exosim.model import build
from exosim.sensors import Differentiator, LowPass, differentiate
from exosim.subject import Subject
from training.models import architecture

SUBJECT = Subject(1.70, 67.0, "male")


# ---- cycle fit ---------------------------------------------------------------------------------

def test_banded_normal_equations_step_equals_the_dense_solve() -> None:
    """The banded + border + Woodbury step of the cycle fit equals a dense solve of the same
    damped normal equations, for residual rows that each touch 4 neighbouring knots (wrapping
    around the cycle) and some of the touchdowns."""
    rng = np.random.default_rng(0)
    n_var = 5
    n = n_var * N_KNOTS
    rows, cols, vals = [], [], []
    for row in range(6 * N_KNOTS):
        knots = (rng.integers(N_KNOTS) + np.arange(4)) % N_KNOTS
        columns = (np.arange(n_var)[:, None] * N_KNOTS + knots).ravel()
        columns = np.concatenate([columns, n + rng.choice(4, 2, replace=False)])
        rows.append(np.full(len(columns), row))
        cols.append(columns)
        vals.append(rng.standard_normal(len(columns)))
    jac = scipy.sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                          np.concatenate(cols))),
                                  shape=(6 * N_KNOTS, n + 4))
    r, x, damping = rng.standard_normal(jac.shape[0]), rng.standard_normal(n + 4), 1e-2
    normal = _NormalEquations(n_var)
    pins = np.vstack([normal.pins, np.zeros((4, 2))])
    hessian = (jac.T @ jac).toarray() + pins @ pins.T
    gradient = jac.T @ r + pins @ (pins.T @ x)
    hessian[np.diag_indices_from(hessian)] *= 1 + damping
    hessian[np.diag_indices_from(hessian)] += 1e-9
    expected = np.linalg.solve(hessian, -gradient)
    np.testing.assert_allclose(normal.step(x, jac, r, damping), expected, rtol=0,
                               atol=1e-9 * np.abs(expected).max())


# ---- inverse dynamics -------------------------------------------------------------------------

@pytest.mark.parametrize(("scene", "exo"), [("none", ExoSpec()), ("treadmill", ExoSpec()),
                                           ("none", None)])
def test_inverse_pass_equals_mj_inverse(scene: str, exo: ExoSpec | None) -> None:
    """With the exo (rotor armature, joint damping) and the belt, and for the person alone (no
    passive forces: the pass skips `mj_passive`), at random states."""
    model = _id_model(build(SUBJECT, exo=exo, scene=scene).model)
    assert bool(model.dof_armature.any() and model.dof_damping.any()) == (exo is not None)
    rng = np.random.default_rng(0)
    n = 20
    qpos = np.tile(model.qpos0, (n, 1)) + 0.3 * rng.standard_normal((n, model.nq))
    qpos[:, 3:7] /= np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)  # the root quaternion
    qvel, qacc = rng.standard_normal((n, model.nv)), 5 * rng.standard_normal((n, model.nv))
    pelvis = model.body("pelvis").id
    found = _inverse_pass(model, qpos, qvel, qacc, pelvis)
    data = mujoco.MjData(model)
    for i in range(n):
        data.qpos[:], data.qvel[:], data.qacc[:] = qpos[i], qvel[i], qacc[i]
        mujoco.mj_inverse(model, data)
        scale = np.abs(data.qfrc_inverse).max()
        np.testing.assert_allclose(found.qfrc[i], data.qfrc_inverse, rtol=0, atol=1e-12 * scale)
        np.testing.assert_array_equal(found.site_pos[i], data.site_xpos)
        np.testing.assert_array_equal(found.cdof[i], data.cdof)
        np.testing.assert_array_equal(found.com[i], data.subtree_com[pelvis])


def test_bounded_least_norm_holds_an_unknown_at_its_bound_and_solves_the_rest() -> None:
    """min x1^2 + x2^2 with x1 + x2 = 2 and x1 <= 0.5: (0.5, 1.5), where solving and then clipping
    would give (0.5, 1) and miss the target; a second sample needs no bound: (1, 1)."""
    a = np.ones((2, 1, 2))
    x = _bounded_least_norm(a, np.zeros((2, 2)), np.ones((2, 2)), np.full((2, 1), 2.0),
                            np.full((2, 2), -np.inf), np.array([[0.5, np.inf], [np.inf, np.inf]]))
    np.testing.assert_allclose(x, [[0.5, 1.5], [1.0, 1.0]], atol=1e-12)


def test_stance_progress_counts_each_stance_from_its_heel_strike() -> None:
    """The right foot's last stance, cut off by the end after one sample, is taken to last as
    long as its whole stance before (4 samples); the left foot has no whole stance to go by."""
    stance = np.array([[1, 1, 0, 0, 1, 1, 1, 1], [0, 1, 1, 1, 1, 0, 0, 1]], bool).T
    expected = np.array([[0.25, 0.75, 0, 0, 0.125, 0.375, 0.625, 0.875],
                         [0, 0.125, 0.375, 0.625, 0.875, 0, 0, 0.125]]).T
    np.testing.assert_array_equal(stance_progress(stance), expected)


def test_load_shares_pass_from_the_trailing_to_the_leading_foot() -> None:
    """Left stance, double support (right just landed: it leads), right stance, then a long
    double support (standing) where the share follows the zero-moment point."""
    rate = 100.0
    stance = np.zeros((80, 2), bool)
    stance[:14, 0] = stance[10:30, 1] = True  # double support 10..13, right leading
    stance[30:, :] = True  # 0.5 s: standing
    force = np.tile([0.0, 0.0, 600.0], (80, 1))
    prior = np.zeros((80, 2, 2))
    prior[:, 1, 0] = 0.4  # right foot 0.4 m ahead of the left
    moment = np.zeros((80, 3))
    moment[:, 1] = -600.0 * 0.1  # zero-moment point 0.1 m ahead of the left foot: 1/4 of the way
    shares = load_shares(stance, rate, force, moment, prior)
    np.testing.assert_array_equal(shares[:10], [[1.0, 0.0]] * 10)
    u = (np.arange(4) + 0.5) / 4
    rise = u**3 * (10 - 15 * u + 6 * u**2)
    np.testing.assert_array_equal(shares[10:14, 1], rise)
    np.testing.assert_array_equal(shares[10:14, 0], 1 - rise)
    np.testing.assert_array_equal(shares[14:30], [[0.0, 1.0]] * 16)
    np.testing.assert_allclose(shares[30:], [[0.75, 0.25]] * 50, rtol=0, atol=1e-12)


# ---- the control loop's filters -----------------------------------------------------------------

def test_lowpass_restarts_at_rest_after_reset() -> None:
    x = np.random.default_rng(1).normal(scale=30.0, size=(300, 2))
    lowpass = LowPass(6.0, 100.0)
    expected = lfilter(lowpass.b, lowpass.a, x, axis=0)
    np.testing.assert_array_equal(np.array([lowpass.step(*row.tolist()) for row in x]), expected)
    lowpass.reset()
    np.testing.assert_array_equal(lowpass.step(*x[0].tolist()), expected[0])


def test_streaming_differentiator_is_the_training_datas_bit_for_bit() -> None:
    """Dropped readings (held), a joint that starts late: as `exosim.sensors.differentiate`."""
    rng = np.random.default_rng(2)
    angle = 0.4 * np.sin(np.linspace(0, 12, 400))[:, None] + 0.01 * rng.normal(size=(400, 2))
    angle[:7, 1] = np.nan  # the right encoder's first readings are missing
    angle[rng.random((400, 2)) < 0.05] = np.nan
    held, velocity, acceleration = differentiate(angle, 100.0)
    differentiator = Differentiator(100.0)
    streamed = []
    for row in angle:
        streamed.append(differentiator.step(*row.tolist()))
    np.testing.assert_array_equal(np.array(streamed), np.hstack([held, velocity, acceleration]))


# ---- the GRU step and the decoders as linear pieces ---------------------------------------------

def _random_weights(method: str, path, seed: int = 0):
    """A GRU weights file of `method` with random tensors (initialisation-sized) and input
    normalisation."""
    arch = architecture("gru", method)
    rng = np.random.default_rng(seed)
    tensors = {name: rng.normal(scale=1.0 / math.sqrt(shape[-1]), size=shape)
               for name, shape in expected_shapes(arch, 100).items()}
    x_mean, x_sd = rng.normal(scale=0.2, size=6), rng.uniform(0.5, 20.0, 6)
    save_weights(path, tensors, arch, 100.0, 100, x_mean, x_sd,
                 np.array([68.0, 1.70]), np.array([10.0, 0.07]),
                 BodyRange((50.0, 90.0), (1.55, 1.85)), {}, "test")
    return load_weights(path)


def _textbook_gru(weights, x: np.ndarray) -> np.ndarray:
    """Estimator output (T,) of one leg's raw inputs x (T, 6), every sample since h = 0, by
    torch.nn.GRU's equations as written (float64, tanh, no folding)."""
    t = {k: v.astype(np.float64) for k, v in weights.tensors.items()}
    w_ih, w_hh = t["estimator.body.gru.weight_ih_l0"], t["estimator.body.gru.weight_hh_l0"]
    b_ih, b_hh = t["estimator.body.gru.bias_ih_l0"], t["estimator.body.gru.bias_hh_l0"]
    n = w_hh.shape[1]
    h, out = np.zeros(n), []
    for row in (x - weights.x_mean) / weights.x_sd:
        gi, gh = w_ih @ row + b_ih, w_hh @ h + b_hh
        r, z = (1.0 / (1.0 + np.exp(-(gi[k * n:(k + 1) * n] + gh[k * n:(k + 1) * n])))
                for k in (0, 1))
        h = (1 - z) * np.tanh(gi[2 * n:] + r * gh[2 * n:]) + z * h
        out.append(t["estimator.head.weight"][0] @ h + t["estimator.head.bias"][0])
    return np.array(out)


def test_streaming_gru_step_is_the_textbook_gru(tmp_path) -> None:
    """The fused product (both legs, the right one mirrored, normalisation folded in) with the
    state kept as (h + 1) / 2 and logistic functions only: torch's GRU equations within 1e-12,
    over 300 ticks of gait-sized kinematics (angles ~0.5 rad, velocities ~3 rad/s,
    accelerations ~30 rad/s²)."""
    weights = _random_weights("gmf", tmp_path / "w.safetensors", seed=4)
    time_s = np.arange(300) / 100.0
    phase = 2 * np.pi * time_s[:, None] + [0.0, np.pi]  # (T, 2) the legs in antiphase
    x = np.hstack([0.5 * np.sin(phase), 3.0 * np.cos(phase), -30.0 * np.sin(phase)])
    estimator = GRUEstimator(weights, "streaming")
    got = np.array([estimator.tick(row) for row in x])  # (T, 2)
    np.testing.assert_allclose(got[:, 0], _textbook_gru(weights, x), rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[:, 1], _textbook_gru(weights, x[:, MIRROR]), rtol=0,
                               atol=1e-12)
    for mode in ("streaming", "exact"):  # the control loop's floats are `tick`'s values
        as_array, as_floats = GRUEstimator(weights, mode), GRUEstimator(weights, mode)
        for row in x[:150]:
            assert as_floats.tick_floats(row) == as_array.tick(row).tolist()


@pytest.mark.parametrize("method", ["b1", "gmf", "gmf_invertible"])
def test_decoder_pieces_equal_the_decoder(method: str, tmp_path) -> None:
    decoder = Decoder(_random_weights(method, tmp_path / "w.safetensors"))
    value = np.concatenate([np.linspace(-20.0, 20.0, 4001), [-1e6, 1e6]])
    for q in ([55.0, 1.60], [68.0, 1.70], [90.0, 1.85]):
        pieces = decoder.for_body(np.array(q))
        expected = decoder.decode(value, np.array(q))
        got = np.array([pieces(v) for v in value])
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)
        assert list(pieces.breaks) == sorted(pieces.breaks)
        values = value.tolist()
        assert [pieces.pair(a, b) for a, b in zip(values, values[::-1], strict=True)] \
            == [(pieces(a), pieces(b)) for a, b in zip(values, values[::-1], strict=True)]


def test_piecewise_linear_of_a_rectifier_chain() -> None:
    """|x| = relu(x) + relu(-x): two pieces meeting at 0; slopes from the hand."""
    chain = [(np.array([[1.0, -1.0]]), np.zeros(2)), np.zeros(2),
             (np.array([[1.0], [1.0]]), np.zeros(1))]
    pieces = piecewise_linear(chain)
    assert pieces.breaks == (0.0,) and pieces.slopes == (-1.0, 1.0)
    assert [pieces(x) for x in (-2.0, 0.0, 3.0)] == [2.0, 0.0, 3.0]


def test_walking_detector_is_the_range_over_its_window() -> None:
    """The monotonic queues give the rule on the last `window` valid differences (the first
    valid one filling the window), with hysteresis, invalid samples skipped."""
    rng = np.random.default_rng(3)
    detector = WalkingDetector(0.01, window_s=0.2)  # 20 samples
    amplitude = np.repeat(rng.uniform(0.0, 0.4, 30), 20)  # bouts of walking and standing
    angles = amplitude[:, None] * np.sin(np.arange(600) / 8)[:, None] * [1, -1] + 0.3
    angles[rng.random(600) < 0.1, 0] = np.nan
    window, walking = [], False
    for angle in angles:
        difference = float(angle[0] - angle[1]) if np.isfinite(angle).all() else None
        if difference is not None:
            window = [*(window or [difference] * 20)[1:], difference]
            threshold = WALKING_OFF_RAD if walking else WALKING_ON_RAD
            walking = max(window) - min(window) > threshold
        assert detector.step(difference) == walking


def test_clip_is_min_max() -> None:
    values = [-math.inf, -1e300, -20.0, -19.999, -0.0, 0.0, 3.5, 20.0, 20.5, 1e300, math.inf]
    for limit in (0.5, 20.0):
        for x in values:
            assert clip(x, limit) == min(max(x, -limit), limit)


def test_safety_limit_is_the_clip_chain() -> None:
    """One clip to the intersection of ±peak and the rate limit's range around the output gives
    clip(out + clip(clip(command, peak) − out, step), peak) to rounding, and never leaves ±peak;
    a non-finite command keeps the output."""
    rng = np.random.default_rng(4)
    for _ in range(20000):
        peak, step = rng.uniform(0.5, 60.0), rng.uniform(0.05, 30.0)
        output = rng.uniform(-peak, peak) if rng.random() < 0.8 else rng.choice([-peak, peak])
        command = rng.choice([rng.uniform(-2 * peak, 2 * peak), output + rng.uniform(-1, 1),
                              rng.choice([-1e300, 1e300, peak, -peak])])
        expected = clip(output + clip(clip(command, peak) - output, step), peak)
        got = _limited(output, command, peak, step)
        assert abs(got - expected) <= 1e-12 * peak and abs(got) <= peak
    for command in (math.nan, math.inf, -math.inf):
        assert _limited(3.0, command, 20.0, 3.0) == 3.0


# ---- the gait-phase controller ------------------------------------------------------------------

def _vectorised_oscillator(dt: float, x: np.ndarray, frequency_hz: float) -> np.ndarray:
    """(phi_1..3, w, a_0, a_1..3) after each sample of x (NaN: run free), by the module
    docstring's equations on numpy arrays."""
    harmonics = np.arange(1, 4)
    phase, omega, offset = np.zeros(3), 2 * math.pi * frequency_hz, 0.0
    amplitude = np.array([0.3, 0.0, 0.0])
    states = []
    for value in x:
        sin, cos = np.sin(phase), np.cos(phase)
        error = 0.0 if math.isnan(value) else value - offset - float(amplitude @ sin)
        normalised = error / max(float(amplitude.sum()), A_MIN_RAD)
        phase = (phase + dt * (harmonics * omega + NU_PHI * normalised * cos)) % (2 * math.pi)
        omega = min(max(omega + dt * NU_OMEGA * normalised * cos[0], 2 * math.pi * 0.3),
                    2 * math.pi * 2.0)
        amplitude = amplitude + dt * ETA * error * sin
        offset += dt * ETA * error
        states.append([*phase, omega, offset, *amplitude])
    return np.array(states)


def test_oscillator_float_step_is_the_vectorised_equations() -> None:
    """Three harmonics written out on floats against the equations on arrays, over 20 s of a
    noisy 1.1 Hz stride with dropped samples (run free)."""
    rng = np.random.default_rng(5)
    time_s = np.arange(2000) * 0.01
    x = 0.8 * np.sin(2 * np.pi * 1.1 * time_s) + 0.1 * np.sin(4 * np.pi * 1.1 * time_s + 1.0)
    x += 0.01 * rng.standard_normal(x.size)
    x[rng.random(x.size) < 0.05] = math.nan
    oscillator = AdaptiveOscillator(0.01, frequency_hz=0.9)
    got = []
    for value in x.tolist():
        oscillator.step(None if math.isnan(value) else value)
        got.append([*oscillator.phase_rad, oscillator.omega_rad_s, oscillator.offset_rad,
                    *oscillator.amplitude_rad])
    expected = _vectorised_oscillator(0.01, x, 0.9)
    wrapped = (np.array(got)[:, :3] - expected[:, :3] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.array(got)[:, 3:], expected[:, 3:], rtol=0, atol=1e-9)


def test_phase_controller_float_profile_is_the_profile() -> None:
    controller = GaitPhaseController(extension_nm=7.0, flexion_nm=3.5, extension_phase=0.95,
                                     flexion_phase=0.02, width=0.3)
    phase = np.linspace(-0.5, 1.5, 2001)
    got = np.array([controller._profile_nm(p) for p in phase.tolist()])
    np.testing.assert_allclose(got, controller.profile(phase), rtol=0, atol=1e-12)
