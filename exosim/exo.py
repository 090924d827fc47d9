"""The hip exoskeleton's parameters.

The exo is a belt with a back frame on the pelvis, two motor housings on the hip flexion axes and
two thigh links with cuffs (`assets/mjcf/hip_exo.xml`). In this version the motor axes are aligned
with the person's hip flexion joints: the motors act on those joints and the encoders read them, so
the exo adds no joint of its own and no misalignment forces. Defaults describe a portable quasi-
direct-drive device; published portable hip exos weigh 2.1-3.5 kg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


@dataclass(frozen=True)
class ExoSpec:
    """Hip exoskeleton parameters.

    Attributes:
        belt_mass_kg: belt and back frame (battery, electronics), kg.
        motor_mass_kg: one motor housing (stator side, rides on the pelvis), kg.
        thigh_link_mass_kg: one thigh link with its cuff (moves with the thigh), kg.
        rotor_inertia_kg_m2: motor rotor inertia about its axis, kg·m².
        gear_ratio: motor turns per joint turn; the rotor adds rotor_inertia × gear_ratio² to the
            hip flexion joint (armature).
        peak_torque_nm: torque limit at the joint, ±Nm.
        torque_rate_limit_nm_per_s: largest change of commanded torque, Nm/s.
        friction_torque_nm: unpowered Coulomb friction at the joint, Nm.
        damping_nm_s_per_rad: unpowered viscous damping at the joint, Nm·s/rad.
        encoder_bits: resolution of the joint-side absolute encoder, bits per turn.
        encoder_noise_rad: standard deviation of white encoder noise, rad.
        encoder_delay_s: transport delay of encoder readings, s.
        encoder_rate_hz: encoder sampling rate, Hz.
        command_rate_hz: rate at which torque commands are applied, Hz.
    """

    belt_mass_kg: float = 1.2
    motor_mass_kg: float = 0.6
    thigh_link_mass_kg: float = 0.4
    rotor_inertia_kg_m2: float = 5.0e-5
    gear_ratio: float = 9.0
    peak_torque_nm: float = 20.0
    torque_rate_limit_nm_per_s: float = 300.0
    friction_torque_nm: float = 0.3
    damping_nm_s_per_rad: float = 0.05
    encoder_bits: int = 14
    encoder_noise_rad: float = 0.0
    encoder_delay_s: float = 0.0
    encoder_rate_hz: float = 100.0
    command_rate_hz: float = 100.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) \
                    or not math.isfinite(value):
                raise ValueError(f"ExoSpec.{f.name} = {value!r} must be a finite number")
        positive = ("belt_mass_kg", "motor_mass_kg", "thigh_link_mass_kg", "gear_ratio",
                    "peak_torque_nm", "torque_rate_limit_nm_per_s", "encoder_rate_hz",
                    "command_rate_hz")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"ExoSpec.{name} = {getattr(self, name)!r} must be > 0")
        for name in ("rotor_inertia_kg_m2", "friction_torque_nm", "damping_nm_s_per_rad",
                     "encoder_noise_rad", "encoder_delay_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"ExoSpec.{name} = {getattr(self, name)!r} must be >= 0")
        if not isinstance(self.encoder_bits, int) or not 8 <= self.encoder_bits <= 24:
            raise ValueError(f"ExoSpec.encoder_bits = {self.encoder_bits!r} must be an integer "
                             "in [8, 24]")

    @property
    def total_mass_kg(self) -> float:
        """Mass of the whole device, kg."""
        return self.belt_mass_kg + 2 * (self.motor_mass_kg + self.thigh_link_mass_kg)

    @property
    def armature_kg_m2(self) -> float:
        """Rotor inertia reflected to the joint through the gear, kg·m²."""
        return self.rotor_inertia_kg_m2 * self.gear_ratio**2

    @property
    def encoder_resolution_rad(self) -> float:
        """One encoder count, rad."""
        return 2 * math.pi / 2**self.encoder_bits

    def backdrive_torque_nm(self, velocity_rad_s: float) -> float:
        """Torque needed to move the unpowered joint at `velocity_rad_s`, Nm."""
        return self.friction_torque_nm + self.damping_nm_s_per_rad * abs(velocity_rad_s)
