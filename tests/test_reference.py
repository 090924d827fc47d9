"""Physiological and physical checks of exosim.reference (no raw data is read)."""

import math

import numpy as np
import pytest

from exosim import reference as ref

PHASE = np.linspace(0.0, 1.0, 400, endpoint=False)
GRID = np.linspace(*ref.SPEED_STAR_RANGE, 40)
NATURAL = 0.40  # v* of self-selected adult walking (about 1.2 m/s, L = 0.9 m)


def angles_deg(speed_star: float) -> dict[str, np.ndarray]:
    return {k: np.rad2deg(v) for k, v in ref.joint_angles(speed_star, PHASE).items()}


def test_api_shapes():
    assert ref.JOINTS == (
        "pelvis_tilt", "pelvis_obliquity", "pelvis_rotation", "hip_flexion", "hip_adduction",
        "hip_rotation", "knee_flexion", "ankle_dorsiflexion", "lumbar_extension",
        "lumbar_bending", "lumbar_rotation",
    )  # fmt: skip
    coefs = ref.joint_coefficients(NATURAL)
    assert set(coefs) == set(ref.JOINTS)
    for c in coefs.values():
        assert c.shape == (2 * ref.N_HARMONICS + 1,)
        assert np.all(np.isfinite(c))


def test_speed_range_covers_project():
    lo, hi = ref.SPEED_STAR_RANGE
    for v in (0.5, 1.85):
        for leg in (0.70, 1.10):
            assert lo <= ref.dimensionless_speed(v, leg) <= hi
    assert ref.LEG_LENGTH_OVER_HEIGHT == pytest.approx(0.53, abs=0.02)


def test_sagittal_physiology_at_natural_speed():
    a = angles_deg(NATURAL)
    st = ref.spatiotemporal(NATURAL)
    hip, knee, ankle = a["hip_flexion"], a["knee_flexion"], a["ankle_dorsiflexion"]
    swing = PHASE > st.stance_fraction
    assert 35.0 <= np.ptp(hip) <= 50.0
    assert 15.0 <= hip[0] <= 35.0  # flexed at heel strike (pelvis frame)
    assert 0.40 <= PHASE[np.argmin(hip)] <= st.stance_fraction  # extension peak late in stance
    assert np.min(hip) < -5.0
    assert 55.0 <= np.max(knee[swing]) <= 70.0
    assert 0.0 <= knee[0] <= 10.0
    assert np.max(knee[PHASE < 0.3]) < 25.0  # loading-response flexion, well below swing peak
    i = np.argmin(ankle)
    assert st.stance_fraction <= PHASE[i] <= st.stance_fraction + 0.1  # just after toe-off
    assert -25.0 <= ankle[i] <= -12.0
    assert -8.0 <= ankle[0] <= 5.0
    assert 5.0 <= np.max(ankle[~swing]) <= 18.0  # stance dorsiflexion


def test_pelvis_and_frontal_physiology():
    a = angles_deg(NATURAL)
    assert abs(np.mean(a["pelvis_tilt"])) < 1.5  # level pelvis in standing = walking mean
    assert np.ptp(a["pelvis_tilt"]) < 5.0
    assert 0.05 <= PHASE[np.argmax(a["pelvis_obliquity"])] <= 0.25  # swing side drops
    assert 2.0 <= np.max(a["pelvis_obliquity"]) <= 8.0
    assert a["pelvis_rotation"][0] > 2.0  # reference side forward at heel strike
    assert 0.05 <= PHASE[np.argmax(a["hip_adduction"])] <= 0.30
    for j in ("lumbar_extension", "lumbar_bending", "lumbar_rotation"):
        assert abs(np.mean(a[j])) < 0.1
        assert np.max(np.abs(a[j])) < 20.0
    assert a["lumbar_rotation"][0] < 0.0  # trunk counter-rotates against the pelvis


def test_speed_trends():
    slow, fast = angles_deg(0.25), angles_deg(0.65)
    assert np.ptp(fast["hip_flexion"]) > np.ptp(slow["hip_flexion"]) + 5.0
    assert np.min(fast["ankle_dorsiflexion"]) < np.min(slow["ankle_dorsiflexion"]) - 3.0


def test_timing_versus_speed():
    st = [ref.spatiotemporal(v) for v in GRID]
    stance = np.array([s.stance_fraction for s in st])
    ds = np.array([s.double_support_fraction for s in st])
    cadence = np.array([s.cadence_star for s in st])
    step = np.array([s.step_length_star for s in st])
    assert np.all(np.diff(stance) < 0) and np.all(np.diff(ds) < 0)
    assert np.all(np.diff(cadence) > 0) and np.all(np.diff(step) > 0)
    # 0.58-0.70 over the data; the range ends (0.5 and 1.85 m/s) reach slightly beyond.
    assert np.all((stance > 0.56) & (stance < 0.74))
    assert 0.60 <= ref.spatiotemporal(NATURAL).stance_fraction <= 0.65
    assert 0.10 <= ref.spatiotemporal(NATURAL).double_support_fraction <= 0.14
    # symmetric gait: stance = half a cycle + the first double support
    np.testing.assert_allclose(stance - 0.5, ds, atol=0.015)
    # v* = cadence* x step length* (both fitted independently)
    np.testing.assert_allclose(cadence * step, GRID, rtol=0.03)


def test_timing_sds_positive_and_plausible():
    for v in GRID:
        s = ref.spatiotemporal(v)
        assert 0.0 < s.stance_fraction_sd < 0.07
        assert 0.0 < s.double_support_fraction_sd < 0.07
        assert 0.0 < s.cadence_star_sd < 0.1 * s.cadence_star + 0.05
        assert 0.0 < s.step_length_star_sd < 0.2 * s.step_length_star


def test_stride_frequency():
    f = ref.stride_frequency_hz(1.3, 0.90)
    assert 0.85 <= f <= 1.05  # adult natural walking, about 105-125 steps/min
    st = ref.spatiotemporal(ref.dimensionless_speed(1.3, 0.90))
    assert f == pytest.approx(st.stride_frequency_hz(0.90))
    assert ref.stride_frequency_hz(1.8, 0.9) > ref.stride_frequency_hz(0.6, 0.9)


def test_joint_sd():
    for v in GRID:
        sd = ref.joint_sd(v)
        assert set(sd) == set(ref.JOINTS)
        assert all(0.0 < math.degrees(x) < 15.0 for x in sd.values())


def test_curves_periodic():
    for c in ref.joint_coefficients(NATURAL).values():
        assert ref.fourier_series(c, 0.0) == pytest.approx(ref.fourier_series(c, 1.0), abs=1e-12)
        # slope matches across the wrap too
        d0 = ref.fourier_series(c, 1e-6) - ref.fourier_series(c, 0.0)
        d1 = ref.fourier_series(c, 1.0) - ref.fourier_series(c, 1.0 - 1e-6)
        assert d0 == pytest.approx(d1, abs=1e-9)


def test_smooth_in_speed():
    h = 1e-3
    prev = None
    for v in np.linspace(ref.SPEED_STAR_RANGE[0] + h, ref.SPEED_STAR_RANGE[1] - h, 60):
        lo, hi = angles_deg(v - h), angles_deg(v + h)
        slope = np.array([np.max(np.abs(hi[j] - lo[j])) / (2 * h) for j in ref.JOINTS])
        assert np.all(slope < 300.0)  # deg per unit v*: < 3 deg per 0.01 change of v*
        if prev is not None:
            assert np.all(np.abs(slope - prev) < 30.0)  # C1: the slope itself changes gently
        prev = slope


def test_clipped_outside_range():
    lo, hi = ref.SPEED_STAR_RANGE
    for inside, outside in ((lo, lo - 0.1), (hi, hi + 0.2)):
        a, b = ref.joint_coefficients(inside), ref.joint_coefficients(outside)
        for j in ref.JOINTS:
            np.testing.assert_array_equal(a[j], b[j])
        assert (
            ref.spatiotemporal(outside).stance_fraction
            == ref.spatiotemporal(inside).stance_fraction
        )


def test_normative_moment_signs():
    for source in ("winter_adults", "schwartz2008_children"):
        for band in ref.normative_bands("hip_flexion_moment", source):
            early = band.mean[(band.pct >= 2) & (band.pct <= 16)]
            late = band.mean[(band.pct >= 40) & (band.pct <= 60)]
            assert early.min() < -0.2  # hip extensor in loading response
            assert late.max() > 0.2  # hip flexor in late stance
        for band in ref.normative_bands("ankle_dorsiflexion_moment", source):
            if band.speed_label != "Very Slow":
                assert band.mean.min() < -1.0  # plantarflexor push-off
            assert band.pct[np.argmin(band.mean)] < 60
        for band in ref.normative_bands("knee_flexion_moment", source):
            if band.speed_label != "Very Slow":  # Schwartz Very Slow: no stance knee extensor
                assert band.mean[(band.pct >= 6) & (band.pct <= 20)].min() < -0.1  # knee extensor


def test_normative_grf_and_power():
    for band in ref.normative_bands("grf_vertical"):
        assert band.unit == "BW"
        assert 0.9 <= band.mean.max() <= 1.6
        assert band.mean[band.pct >= 70].max() < 0.1  # swing
    for band in ref.normative_bands("hip_power", "winter_adults"):
        assert band.mean[(band.pct >= 50) & (band.pct <= 70)].max() > 0.3  # H3 pull-off


def test_normative_ground_forces_balance_over_the_stride():
    # Steady walking: one foot's vertical impulse over a stride is half the body weight's, its
    # fore-aft impulse about zero (braking first, then propulsion): checks units, signs and the
    # mass normalisation of every source (subject01: force plates / 72.6 kg).
    for vertical, fore_aft in zip(ref.normative_bands("grf_vertical"),
                                  ref.normative_bands("grf_fore_aft"), strict=True):
        assert (vertical.source, vertical.speed_label) == (fore_aft.source, fore_aft.speed_label)
        assert np.mean(vertical.mean[:-1]) == pytest.approx(0.5, abs=0.04)
        assert abs(np.mean(fore_aft.mean[:-1])) < 0.015
        assert fore_aft.mean[(fore_aft.pct >= 4) & (fore_aft.pct <= 14)].max() < 0  # braking


def test_normative_bands_structure():
    assert {"hip_flexion", "knee_flexion", "ankle_dorsiflexion", "hip_flexion_moment",
            "grf_vertical", "hip_power"} <= set(ref.normative_variables())  # fmt: skip
    for var in ref.normative_variables():
        for b in ref.normative_bands(var):
            assert b.pct.shape == b.mean.shape == b.sd.shape
            assert b.pct[0] == 0 and b.pct[-1] == 100
            assert np.all(b.sd >= 0)
            assert math.isnan(b.speed_star) == (b.source in ("winter_adults",
                                                              "opensim_subject01"))
    with pytest.raises(KeyError):
        ref.normative_bands("no_such_variable")


def test_model_matches_its_angle_bands():
    """The fitted model and the committed Bovi bands use one mapping: model at each task's v*
    stays close to that task's mean curve."""
    for joint in ("hip_flexion", "knee_flexion", "ankle_dorsiflexion"):
        for band in ref.normative_bands(joint, "bovi2011_adults"):
            model = ref.joint_angles(band.speed_star, band.pct / 100.0)[joint]
            rmse = math.degrees(float(np.sqrt(np.mean((model - band.mean) ** 2))))
            assert rmse < 1.5, (joint, band.speed_label, rmse)
