"""Subject validation and de Leva segment parameters."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exosim.anthropometry import body_dimensions
from exosim.exo import ExoSpec
from exosim.subject import Subject

FIELDS_OUT_OF_RANGE = [
    ("height_m", dict(height_m=1.2, mass_kg=50.0)),
    ("height_m", dict(height_m=2.3, mass_kg=90.0)),
    ("height_m", dict(height_m=math.nan, mass_kg=60.0)),
    ("mass_kg", dict(height_m=1.7, mass_kg=30.0)),
    ("mass_kg", dict(height_m=2.05, mass_kg=160.0)),
    ("bmi", dict(height_m=2.0, mass_kg=50.0)),   # BMI 12.5
    ("bmi", dict(height_m=1.45, mass_kg=100.0)),  # BMI 47.6
]


@pytest.mark.parametrize(("field", "kwargs"), FIELDS_OUT_OF_RANGE)
def test_out_of_range_values_name_field_value_and_range(field, kwargs):
    with pytest.raises(ValueError, match=rf"Subject\.{field} = .* allowed range \["):
        Subject(**kwargs)


def test_unknown_sex_is_rejected():
    with pytest.raises(ValueError, match=r"Subject\.sex = 'other' is not one of"):
        Subject(1.7, 70.0, "other")


@settings(max_examples=200, deadline=None)
@given(field=st.sampled_from(["height_m", "mass_kg", "sex", "seed"]), data=st.data())
def test_every_invalid_field_raises_naming_it(field, data):
    bad = {
        "height_m": st.one_of(st.floats(max_value=1.399), st.floats(min_value=2.101)),
        "mass_kg": st.one_of(st.floats(max_value=34.99), st.floats(min_value=150.01)),
        "sex": st.text().filter(lambda s: s not in ("male", "female")),
        "seed": st.integers(max_value=-1),
    }[field]
    kwargs = {"height_m": 1.75, "mass_kg": 70.0, "sex": "male", "seed": 0,
              field: data.draw(bad)}
    with pytest.raises(ValueError, match=rf"Subject\.{field}"):
        Subject(**kwargs)


@pytest.mark.parametrize("sex", ["male", "female"])
def test_segment_masses_sum_to_body_mass(sex):
    dims = body_dimensions(Subject(1.70, 67.0, sex))
    assert dims.total_mass_kg == pytest.approx(67.0, rel=1e-9)


def test_segment_fractions_match_de_leva_table_4():
    # Independent figures: de Leva 1996 Table 4 male thigh 14.16 %, shank 4.33 %, foot 1.37 %.
    dims = body_dimensions(Subject(1.741, 100.0, "male"))
    assert dims.inertials["thigh_r"].mass_kg == pytest.approx(14.16, rel=2e-3)
    assert dims.inertials["shank_r"].mass_kg == pytest.approx(4.33, rel=2e-3)
    assert dims.inertials["foot_r"].mass_kg == pytest.approx(1.37, rel=2e-3)
    # Thigh length 422.2 mm at the reference stature; CoM 40.95 % from the hip.
    assert dims.thigh_m == pytest.approx(0.4222, abs=1e-4)
    assert -dims.inertials["thigh_r"].com_m[2] == pytest.approx(0.4095 * 0.4222, abs=1e-4)


def test_leg_length_is_about_half_the_height():
    # Hip-joint-centre height is ~0.53 of stature in adults (Winter's segment proportions).
    for sex in ("male", "female"):
        dims = body_dimensions(Subject(1.70, 67.0, sex))
        assert 0.49 < dims.hip_height_m / 1.70 < 0.55


def test_exo_spec_defaults_and_validation():
    exo = ExoSpec()
    assert exo.total_mass_kg == pytest.approx(3.2)
    assert 2.1 <= exo.total_mass_kg <= 3.5  # published portable hip exos
    assert exo.armature_kg_m2 == pytest.approx(exo.rotor_inertia_kg_m2 * exo.gear_ratio**2)
    assert exo.encoder_resolution_rad == pytest.approx(2 * np.pi / 16384)
    assert 0.3 <= exo.backdrive_torque_nm(2.0) <= 0.5  # ~0.4 Nm in good devices
    with pytest.raises(ValueError, match=r"ExoSpec\.peak_torque_nm = -1"):
        ExoSpec(peak_torque_nm=-1)
    with pytest.raises(ValueError, match=r"ExoSpec\.encoder_bits"):
        ExoSpec(encoder_bits=40)
