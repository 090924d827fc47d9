"""`exosim validate gait` (exosim.validation, exosim.validation_report): landmarks on curves
with known answers, the impulse balance of the simulated stride, and the command's files."""

import numpy as np
import pytest

from exosim import reference
from exosim.cli import main
from exosim.model import build
from exosim.subject import DEFAULT_SUBJECT
from exosim.validation import (
    VALIDATION_SPEEDS_M_S,
    check_speed,
    foot_heights,
    force_shape,
    match,
    references,
    roughness,
    winter_group,
)

PCT = np.linspace(0.0, 100.0, 101)


def _two_humps(peak1: float, peak2: float) -> np.ndarray:
    """A vertical GRF over 0-60 % with peaks at 15 % and 45 %, zero in swing."""
    stance = PCT <= 60
    s = PCT / 60
    curve = peak1 * np.exp(-((s - 0.25) / 0.12) ** 2) + peak2 * np.exp(-((s - 0.75) / 0.12) ** 2)
    return np.where(stance, 0.1 + curve, 0.0)


def test_force_shape_finds_the_peaks_and_the_crossing():
    vertical = _two_humps(1.1, 0.9)
    fore_aft = np.where(PCT <= 60, -0.2 * np.sin(2 * np.pi * PCT / 60), 0.0)  # zero at 30 %
    shape = force_shape(PCT, vertical, fore_aft)
    assert shape.stance_pct == pytest.approx(60.0)
    assert shape.peak1_bw == pytest.approx(1.1 + 0.1, abs=0.01)
    assert shape.peak2_bw == pytest.approx(0.9 + 0.1, abs=0.01)
    assert shape.crossing_pct_of_stance == pytest.approx(50.0, abs=0.5)


def test_roughness_is_what_lies_above_the_cutoff():
    rate = 200.0
    t = np.arange(0, 6, 1 / rate)
    smooth = 0.8 * np.sin(2 * np.pi * 0.9 * t) + 0.3 * np.sin(2 * np.pi * 2.7 * t)
    assert np.abs(roughness(smooth, rate)[200:-200]).max() < 0.005  # walking content passes
    spiked = smooth.copy()
    spiked[600:604] += 0.8  # 20 ms, 0.8 Nm/kg: the toe-off spike of issue 16
    assert np.abs(roughness(spiked, rate)).max() > 0.4  # most of the spike shows


def test_foot_heights_follow_the_pelvis():
    built = build(DEFAULT_SUBJECT, scene="none")
    qpos = np.repeat(built.model.qpos0[None], 2, axis=0)
    qpos[1, 2] += 0.1  # the free joint's z: the whole body 0.1 m up
    heights = foot_heights(built, qpos)
    assert heights[0, 0] == pytest.approx(heights[0, 1], abs=1e-9)  # a symmetric pose
    np.testing.assert_allclose(heights[1] - heights[0], 0.1, atol=1e-9)


def test_references_follow_speed_and_dimensionless_speed():
    assert [winter_group(v) for v in (0.5, 1.09, 1.1, 1.54, 1.55, 1.85)] == [
        "slow", "slow", "natural", "natural", "fast", "fast"]


@pytest.fixture(scope="module")
def walk():
    return check_speed(DEFAULT_SUBJECT, 1.25, seconds=4.0, rate_hz=200.0)


def test_the_mean_stride_balances_body_weight_and_speed(walk):
    # A steady periodic stride: the two feet's vertical impulse is body weight × stride time, so
    # one foot's mean over the cycle is 0.5 BW; the fore-aft impulse is zero.
    vertical, _ = walk.curves["grf_vertical"]
    fore_aft, _ = walk.curves["grf_fore_aft"]
    assert vertical[:-1].mean() == pytest.approx(0.5, abs=0.01)
    assert abs(fore_aft[:-1].mean()) < 0.005


def test_matches_compare_like_with_like(walk):
    bands = references(walk, "hip_flexion_moment", VALIDATION_SPEEDS_M_S)
    assert {b.source for b in bands} == {"winter_adults", "schwartz2008_children",
                                         "opensim_subject01"}  # 1.25 is nearest subject01
    schwartz = next(b for b in bands if b.source == "schwartz2008_children")
    nearest = min(reference.normative_bands("hip_flexion_moment", "schwartz2008_children"),
                  key=lambda b: abs(b.speed_star - walk.speed_star))
    assert schwartz.speed_label == nearest.speed_label
    winter = next(b for b in bands if b.source == "winter_adults")
    same = match(walk, winter)
    assert -1.0 <= same.r <= 1.0 and same.rmse > 0
    # the match of a curve with itself: r 1, RMSE 0
    mirror = reference.Band("test", "hip_flexion_moment", "self", walk.speed_star, "Nm/kg", PCT,
                            walk.curves["hip_flexion_moment"][0], np.zeros(101))
    itself = match(walk, mirror)
    assert itself.r == pytest.approx(1.0) and itself.rmse == pytest.approx(0.0, abs=1e-12)
    elsewhere = references(walk, "hip_flexion_moment", (1.2, 1.25))  # 1.2 m/s is nearer
    assert "opensim_subject01" not in {b.source for b in elsewhere}


def test_validate_gait_writes_its_tables_and_figures(tmp_path, capsys):
    out = tmp_path / "validation"
    main(["validate", "gait", "--speeds", "0.9,1.85", "--seconds", "3", "--out", str(out)])
    printed = capsys.readouterr().out
    assert "| default" in printed and "1.85" in printed
    assert {p.name for p in out.iterdir()} == {"summary.md", "matches.csv", "speeds.csv",
                                               "gait_0.90.png", "gait_1.85.png"}
    rows = (out / "matches.csv").read_text().splitlines()
    # 2 speeds × (8 variables × Winter + 8 × Schwartz) + subject01's 5 variables at 0.9 m/s
    assert len(rows) == 1 + 2 * 16 + 5
