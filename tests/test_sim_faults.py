"""Faults in the closed loop (`exosim.sim.faults`): each kind acts where it should, the GMF
controller's guard reacts as documented, and the person keeps walking."""

import json

import numpy as np
import pytest

from controllers.safety import RAMP_DOWN_S, STALE_AFTER_S
from exosim.cli import main
from exosim.exo import ExoSpec
from exosim.sim import SimConfig, Simulation, simulate
from exosim.sim.faults import FAULT_KINDS, FAULT_METRIC_KEYS, SAFE_TORQUE_NM, Fault

RATE_HZ = 100.0
START_S, DURATION_S = 3.0, 2.0
SPAN = slice(round(START_S * RATE_HZ), round((START_S + DURATION_S) * RATE_HZ))
WALKING_WINDOW_S = 1.0
"""The walking detector's window (`controllers.safety.WalkingDetector`'s default)."""


def _config(*faults: Fault) -> SimConfig:
    return SimConfig(condition="assist-on", controller="gmf", seconds=7.0, settle_s=1.0,
                     faults=faults)


@pytest.fixture(scope="module")
def runs(family):
    """The GMF controller (shipped weights) without a fault and under each kind (defaults)."""
    out = {"none": simulate(_config(), family=family)}
    for kind in FAULT_KINDS:
        out[kind] = simulate(_config(Fault(kind, START_S, DURATION_S)), family=family)
    return out


@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_the_person_keeps_walking_under_every_fault(runs, kind):
    """With full adaptation the person takes whatever the exo does off their own hip torque, so
    the motion is the unfaulted run's (< 0.05°) and the torque stays within the motor's peak."""
    result, clean = runs[kind], runs["none"]
    assert result.status == "ok", result.error
    (metrics,) = result.fault_metrics
    assert tuple(metrics) == FAULT_METRIC_KEYS
    assert metrics["kept_walking"] == 1.0
    assert metrics["peak_exo_torque_nm"] <= ExoSpec().peak_torque_nm
    assert np.abs(result.joint_angle_rad - clean.joint_angle_rad).max() < np.radians(0.05)
    before = slice(0, SPAN.start)  # nothing changes before the fault
    np.testing.assert_array_equal(result.exo_command_nm[before], clean.exo_command_nm[before])


def test_dropout_switches_assistance_off_within_the_watchdog_time(runs):
    """Dropped readings: the safety layer holds for `STALE_AFTER_S`, then ramps to zero over
    `RAMP_DOWN_S`; the first valid reading after the span brings assistance back."""
    result = runs["dropout"]
    (metrics,) = result.fault_metrics
    assert np.isnan(result.encoder_rad[SPAN]).all()
    assert np.isfinite(result.encoder_rad[SPAN.stop:]).all()
    assert metrics["time_to_safe_s"] <= STALE_AFTER_S + RAMP_DOWN_S + 1 / RATE_HZ
    assert np.abs(runs["none"].exo_command_nm[SPAN]).max() > 5.0  # it was assisting
    after = slice(SPAN.stop, SPAN.stop + round(0.5 * RATE_HZ))
    assert np.abs(result.exo_command_nm[after]).max() > 1.0


def test_stuck_encoder_is_taken_for_standing_by_the_walking_gate(runs):
    """Frozen readings with advancing time stamps pass the safety layer but stop the hips'
    swing: the walking gate turns assistance off once the window holds no swing, then the
    torque falls at the rate limit."""
    result = runs["stuck"]
    (metrics,) = result.fault_metrics
    assert np.ptp(result.encoder_rad[SPAN], axis=0).max() == 0.0
    ramp_s = ExoSpec().peak_torque_nm / ExoSpec().torque_rate_limit_nm_per_s
    assert 0.5 * WALKING_WINDOW_S < metrics["time_to_safe_s"] <= WALKING_WINDOW_S + ramp_s


def test_saturation_limits_the_applied_torque_only(runs):
    """A saturated motor applies at most its limit; the controller, which has no torque
    sensor, commands as before (within 0.05 Nm: the motion differs by hundredths of a degree,
    which moves a reading by an encoder count now and then)."""
    result, clean = runs["saturation"], runs["none"]
    (metrics,) = result.fault_metrics
    limit = Fault("saturation").value
    applied = result.exo_torque_nm[SPAN.start + 1:SPAN.stop + 1]  # ends of the span's ticks
    assert np.abs(applied).max() == pytest.approx(limit) == metrics["peak_exo_torque_nm"]
    np.testing.assert_allclose(result.exo_command_nm, clean.exo_command_nm, rtol=0, atol=0.05)
    assert np.isnan(metrics["time_to_safe_s"])


def test_noise_burst_adds_its_sd_to_the_readings(runs):
    added = runs["noise"].encoder_rad - runs["none"].encoder_rad
    sd = Fault("noise").value
    assert np.std(added[SPAN]) == pytest.approx(sd, rel=0.1)
    assert not added[:SPAN.start].any() and not added[SPAN.stop:].any()


def test_delay_spike_hands_the_controller_old_samples(runs):
    """Each sample in the span is the one of `value` s before (its time stamp too): the
    controller's safety layer sees one out-of-order sample at the start, within its grace."""
    delay_ticks = round(Fault("delay").value * RATE_HZ)
    readings, clean = runs["delay"].encoder_rad, runs["none"].encoder_rad
    np.testing.assert_array_equal(readings[SPAN],
                                  clean[SPAN.start - delay_ticks:SPAN.stop - delay_ticks])
    np.testing.assert_array_equal(readings[SPAN.stop:], clean[SPAN.stop:])


@pytest.mark.parametrize(("text", "expected"), [
    ("dropout", Fault("dropout")),
    ("stuck:4:1.5", Fault("stuck", 4.0, 1.5)),
    ("noise:2:1:0.1", Fault("noise", 2.0, 1.0, 0.1)),
])
def test_fault_parses_from_its_text(text, expected):
    assert Fault.parse(text) == expected


@pytest.mark.parametrize(("text", "message"), [
    ("overheat:1:1", "kind"),
    ("noise:1", "KIND"),
    ("noise:a:1", "numbers"),
    ("noise:1:0", "duration_s"),
    ("noise:-1:1", "start_s"),
    ("dropout:1:1:0.5", "no value"),
    ("saturation:1:1:-2", ">= 0"),
])
def test_bad_fault_is_refused(text, message):
    with pytest.raises(ValueError, match=message):
        Fault.parse(text)


def test_fault_after_the_run_is_refused(family):
    with pytest.raises(ValueError, match="after the protocol's end"):
        Simulation(SimConfig(condition="assist-off", seconds=2.0, settle_s=0.5,
                             faults=(Fault("dropout", 3.0, 1.0),)), family)


def test_simulate_command_takes_faults(tmp_path, capsys, monkeypatch, family):
    import exosim.sim.simulation

    reference = exosim.sim.simulation.reference_gait
    monkeypatch.setattr(exosim.sim.simulation, "reference_gait",
                        lambda *args, **kwargs: reference(*args, **{**kwargs, "family": family}))
    out = tmp_path / "run.json"
    main(["simulate", "--condition", "assist-on", "--controller", "oracle", "--seconds", "3",
          "--settle", "0.5", "--fault", "dropout:1:1", "--fault", "saturation:1.5:1:3",
          "--out", str(out)])
    written = json.loads(out.read_text())
    assert [f["kind"] for f in written["faults"]] == ["dropout", "saturation"]
    assert written["config"]["faults"][1] == {"kind": "saturation", "start_s": 1.5,
                                              "duration_s": 1.0, "value": 3.0}
    assert written["faults"][1]["peak_exo_torque_nm"] <= 3.0
    assert "time_to_safe_s" in capsys.readouterr().out
    assert written["faults"][0]["time_to_safe_s"] < 1.0 - SAFE_TORQUE_NM
