"""A person to simulate: height, mass and sex, validated on construction.

Segment parameters follow from these through `exosim.anthropometry` (de Leva 1996); `seed` picks the
person's own walking style in `exosim.gait`.
"""

from __future__ import annotations

from dataclasses import dataclass

HEIGHT_RANGE_M = (1.40, 2.10)
MASS_RANGE_KG = (35.0, 150.0)
BMI_RANGE_KG_PER_M2 = (15.0, 45.0)
SEXES = ("male", "female")


def _check_range(field: str, value: float, allowed: tuple[float, float], unit: str) -> None:
    low, high = allowed
    if not (low <= value <= high):  # also rejects NaN
        raise ValueError(f"Subject.{field} = {value!r} {unit} is outside the allowed range "
                         f"[{low}, {high}] {unit}")


@dataclass(frozen=True)
class Subject:
    """A simulated person.

    Attributes:
        height_m: standing height (vertex to floor), m, in [1.40, 2.10].
        mass_kg: body mass, kg, in [35, 150]; BMI = mass / height² must lie in [15, 45] kg/m².
        sex: "male" or "female" (selects de Leva's table).
        name: label used in results; defaults to a description of the body.
        seed: seed of this person's gait style (amplitudes, offsets, timing).
    """

    height_m: float
    mass_kg: float
    sex: str = "male"
    name: str | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for field in ("height_m", "mass_kg"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"Subject.{field} = {value!r} must be a number")
        _check_range("height_m", self.height_m, HEIGHT_RANGE_M, "m")
        _check_range("mass_kg", self.mass_kg, MASS_RANGE_KG, "kg")
        _check_range("bmi", self.bmi, BMI_RANGE_KG_PER_M2, "kg/m²")
        if self.sex not in SEXES:
            raise ValueError(f"Subject.sex = {self.sex!r} is not one of {SEXES}")
        if self.name is not None and not isinstance(self.name, str):
            raise ValueError(f"Subject.name = {self.name!r} must be a string or None")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"Subject.seed = {self.seed!r} must be a non-negative integer")

    @property
    def bmi(self) -> float:
        """Body-mass index, kg/m²."""
        return self.mass_kg / self.height_m**2

    @property
    def label(self) -> str:
        """The name, or a description such as `male_1.75m_70kg`."""
        return self.name or f"{self.sex}_{self.height_m:.2f}m_{self.mass_kg:.0f}kg"

    @property
    def body_parameters(self) -> tuple[float, float]:
        """q = (mass kg, height m), the body parameters of the GMF method."""
        return (self.mass_kg, self.height_m)


DEFAULT_SUBJECT = Subject(height_m=1.70, mass_kg=67.0, sex="male", name="default")
