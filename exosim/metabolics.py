"""Metabolic-cost proxies from the person's joint moments and angular velocities (numpy).

Per joint j, with the internal moment the PERSON produces M_j(t) (N·m, + in the joint's positive
direction) and the joint angular velocity w_j(t) (rad/s, same positive direction):

- joint power P_j = M_j w_j (W): + generation, - absorption.
- positive work W+_j = ∫ max(P_j, 0) dt, negative work W-_j = ∫ max(-P_j, 0) dt (J; W- is a
  magnitude >= 0), so the net work ∫ P_j dt = W+_j - W-_j.
- Margaria-weighted cost E_j = W+_j / 0.25 + W-_j / 1.2 (J): muscle efficiencies of 25 % for
  positive and 120 % for negative work (Margaria R 1968, Int Z Angew Physiol 25:339-351),
  applied joint by joint.
- torque-squared effort Q_j = ∫ M_j² dt (N²·m²·s); normalised Q_j / (m² D) = the time mean of
  (M_j / m)² over the window, (N·m/kg)², i.e. "per kg² per second".

Integration: each integrand (P, M²) is taken as linear between samples; the positive and negative
parts of P are integrated exactly on that piecewise-linear curve, each interval split at its zero
crossing, so W+ - W- equals the trapezoidal ∫ P dt. Strides are cut exactly at the given stride
starts (the curve is evaluated there), not at the nearest samples.

Window: the full strides between the first and last stride start inside the record when there is
at least one, otherwise the whole record. Every quantity covers the window: work (J, J/kg),
rates = window work / (m D) with D the window duration (W/kg), and per-stride means (J/kg per
stride; NaN without a full stride).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from exosim.model import SIDES

PROXY_JOINTS = tuple(f"{joint}_{side}" for side in SIDES
                     for joint in ("hip_flexion", "knee_flexion", "ankle_dorsiflexion"))
"""Joints of `metabolic_proxy_w_per_kg`: sagittal hips, knees and ankles of both legs."""
MARGARIA_POSITIVE_EFFICIENCY = 0.25
MARGARIA_NEGATIVE_EFFICIENCY = 1.2

_PER_JOINT_FIELDS = (
    "positive_work_j", "negative_work_j", "net_work_j",
    "positive_work_j_per_kg", "negative_work_j_per_kg", "margaria_j_per_kg",
    "positive_work_j_per_kg_per_stride", "negative_work_j_per_kg_per_stride",
    "margaria_j_per_kg_per_stride",
    "positive_power_w_per_kg", "negative_power_w_per_kg", "margaria_w_per_kg",
    "torque_squared_n2m2s", "torque_squared_n2m2_per_kg2",
)


def joint_power(moment_nm: np.ndarray, velocity_rad_s: np.ndarray) -> np.ndarray:
    """Joint power P = M w, W (same shape as the inputs, which must match)."""
    moment, velocity = np.asarray(moment_nm, dtype=float), np.asarray(velocity_rad_s, dtype=float)
    if moment.shape != velocity.shape:
        raise ValueError(f"moment_nm has shape {moment.shape} but velocity_rad_s "
                         f"{velocity.shape}; they must match")
    return moment * velocity


def person_moment(total_moment_nm: np.ndarray, exo_torque_nm: np.ndarray) -> np.ndarray:
    """The person's share of the joint moment, N·m: total - exo.

    `total_moment_nm` is the net joint moment inverse dynamics gives for the person with the exo
    (what the joint needs); `exo_torque_nm` is the torque the exo applies about the same joint axis,
    + in the same direction. The muscles supply the rest. Shapes must match.
    """
    total, exo = np.asarray(total_moment_nm, dtype=float), np.asarray(exo_torque_nm, dtype=float)
    if total.shape != exo.shape:
        raise ValueError(f"total_moment_nm has shape {total.shape} but exo_torque_nm "
                         f"{exo.shape}; they must match")
    return total - exo


@dataclass(frozen=True, eq=False)
class MetabolicProxies:
    """Proxies per joint over the window (see the module docstring); per-joint arrays are (J,).

    Attributes:
        joint_names: names of the J joints.
        mass_kg: body mass, kg.
        window_s: (start, end) of the integration window, s.
        stride_starts_s: the S + 1 stride starts bounding the S full strides used, s (empty: none).
        positive_work_j, negative_work_j: W+ and W- (magnitude) over the window, J.
        stride_positive_work_j_per_kg, stride_negative_work_j_per_kg: per stride, J/kg (S, J).
        torque_squared_n2m2s: ∫ M² dt over the window, N²·m²·s.
    """

    joint_names: tuple[str, ...]
    mass_kg: float
    window_s: tuple[float, float]
    stride_starts_s: np.ndarray
    positive_work_j: np.ndarray
    negative_work_j: np.ndarray
    stride_positive_work_j_per_kg: np.ndarray
    stride_negative_work_j_per_kg: np.ndarray
    torque_squared_n2m2s: np.ndarray

    @property
    def duration_s(self) -> float:
        """Window duration D, s."""
        return self.window_s[1] - self.window_s[0]

    @property
    def n_strides(self) -> int:
        """Number S of full strides in the window."""
        return len(self.stride_positive_work_j_per_kg)

    @property
    def net_work_j(self) -> np.ndarray:
        """∫ P dt = W+ - W-, J."""
        return self.positive_work_j - self.negative_work_j

    @property
    def positive_work_j_per_kg(self) -> np.ndarray:
        """W+ / m, J/kg."""
        return self.positive_work_j / self.mass_kg

    @property
    def negative_work_j_per_kg(self) -> np.ndarray:
        """W- / m, J/kg."""
        return self.negative_work_j / self.mass_kg

    @property
    def margaria_j_per_kg(self) -> np.ndarray:
        """Margaria cost (W+ / 0.25 + W- / 1.2) / m, J/kg."""
        return _margaria(self.positive_work_j_per_kg, self.negative_work_j_per_kg)

    @property
    def stride_margaria_j_per_kg(self) -> np.ndarray:
        """Margaria cost per stride, J/kg (S, J)."""
        return _margaria(self.stride_positive_work_j_per_kg, self.stride_negative_work_j_per_kg)

    @property
    def positive_work_j_per_kg_per_stride(self) -> np.ndarray:
        """Mean W+ / m per full stride, J/kg per stride (NaN without a stride)."""
        return _stride_mean(self.stride_positive_work_j_per_kg)

    @property
    def positive_work_j_per_stride(self) -> np.ndarray:
        """Mean W+ per full stride, J per stride (NaN without a stride)."""
        return self.positive_work_j_per_kg_per_stride * self.mass_kg

    @property
    def negative_work_j_per_stride(self) -> np.ndarray:
        """Mean W- per full stride, J per stride (NaN without a stride)."""
        return self.negative_work_j_per_kg_per_stride * self.mass_kg

    @property
    def negative_work_j_per_kg_per_stride(self) -> np.ndarray:
        """Mean W- / m per full stride, J/kg per stride (NaN without a stride)."""
        return _stride_mean(self.stride_negative_work_j_per_kg)

    @property
    def margaria_j_per_kg_per_stride(self) -> np.ndarray:
        """Mean Margaria cost per full stride, J/kg per stride (NaN without a stride)."""
        return _stride_mean(self.stride_margaria_j_per_kg)

    @property
    def positive_power_w_per_kg(self) -> np.ndarray:
        """Mean positive power W+ / (m D), W/kg."""
        return self.positive_work_j_per_kg / self.duration_s

    @property
    def negative_power_w_per_kg(self) -> np.ndarray:
        """Mean negative power (magnitude) W- / (m D), W/kg."""
        return self.negative_work_j_per_kg / self.duration_s

    @property
    def margaria_w_per_kg(self) -> np.ndarray:
        """Margaria metabolic rate, W/kg."""
        return self.margaria_j_per_kg / self.duration_s

    @property
    def torque_squared_n2m2_per_kg2(self) -> np.ndarray:
        """∫ M² dt / (m² D) = mean of (M / m)², (N·m/kg)²."""
        return self.torque_squared_n2m2s / (self.mass_kg**2 * self.duration_s)

    @property
    def metabolic_proxy_w_per_kg(self) -> float:
        """Total positive joint power per kg, summed over the joints, W/kg."""
        return float(self.positive_power_w_per_kg.sum())

    @property
    def per_joint(self) -> dict[str, dict[str, float]]:
        """Joint name → {per-joint quantity name (units in the name) → value}."""
        values = {field: getattr(self, field) for field in _PER_JOINT_FIELDS}
        return {name: {field: float(array[j]) for field, array in values.items()}
                for j, name in enumerate(self.joint_names)}

    def to_dict(self) -> dict[str, float | int | None]:
        """Flat JSON-friendly summary: `<joint>_<quantity>`, `total_<quantity>` (sum over joints),
        `metabolic_proxy_w_per_kg`, `mass_kg`, `n_strides`, `window_start_s`, `window_end_s`,
        `duration_s`. NaN (no full stride) becomes None. Per-stride arrays are left out."""
        summary: dict[str, float | int | None] = {
            "metabolic_proxy_w_per_kg": self.metabolic_proxy_w_per_kg,
            "mass_kg": self.mass_kg, "n_strides": self.n_strides,
            "window_start_s": self.window_s[0], "window_end_s": self.window_s[1],
            "duration_s": self.duration_s,
        }
        for field in _PER_JOINT_FIELDS:
            array = getattr(self, field)
            for name, value in zip(self.joint_names, array, strict=True):
                summary[f"{name}_{field}"] = _json_number(value)
            summary[f"total_{field}"] = _json_number(array.sum())
        return summary


def _margaria(positive: np.ndarray, negative: np.ndarray) -> np.ndarray:
    return positive / MARGARIA_POSITIVE_EFFICIENCY + negative / MARGARIA_NEGATIVE_EFFICIENCY


def _stride_mean(per_stride: np.ndarray) -> np.ndarray:
    if len(per_stride) == 0:
        return np.full(per_stride.shape[1], np.nan)
    return per_stride.mean(axis=0)


def _json_number(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def _insert_times(time: np.ndarray, values: np.ndarray,
                  extra: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Add the times `extra` (inside the record) to the grid, values linearly interpolated."""
    new = extra[~np.isin(extra, time)]
    k = np.searchsorted(time, new)
    weight = ((new - time[k - 1]) / (time[k] - time[k - 1]))[:, None]
    interpolated = values[k - 1] + weight * (values[k] - values[k - 1])
    order = np.argsort(np.concatenate([time, new]), kind="stable")
    return np.concatenate([time, new])[order], np.concatenate([values, interpolated])[order]


def _split_areas(time: np.ndarray, power: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positive and negative (magnitude) areas (N - 1, K) of each interval of the linear curve."""
    dt = np.diff(time)[:, None]
    p0, p1 = power[:-1], power[1:]
    crossing = np.sign(p0) * np.sign(p1) < 0
    span = np.where(crossing, np.abs(p1 - p0), 1.0)
    positive = np.where(crossing, np.maximum(p0, p1) ** 2 / (2 * span),
                        (np.maximum(p0, 0) + np.maximum(p1, 0)) / 2)
    negative = np.where(crossing, np.minimum(p0, p1) ** 2 / (2 * span),
                        -(np.minimum(p0, 0) + np.minimum(p1, 0)) / 2)
    return positive * dt, negative * dt


def _as_series(name: str, values: np.ndarray, n_time: int) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 2 or len(array) != n_time:
        raise ValueError(f"{name} has shape {array.shape}; must be (T, J) with T = {n_time} "
                         f"(the length of time_s)")
    if not np.isfinite(array).all():
        t, j = np.argwhere(~np.isfinite(array))[0]
        raise ValueError(f"{name} is not finite at time index {t}, joint {j}: {array[t, j]}")
    return array


def _check_increasing(name: str, values: np.ndarray) -> None:
    if values.ndim != 1 or not np.isfinite(values).all():
        raise ValueError(f"{name} must be 1-D and finite; got shape {values.shape}")
    steps = np.flatnonzero(np.diff(values) <= 0)
    if steps.size:
        i = steps[0] + 1
        raise ValueError(f"{name} is not strictly increasing at index {i}: "
                         f"{values[i - 1]} then {values[i]}")


def metabolic_proxies(time_s: np.ndarray, moment_nm: np.ndarray, velocity_rad_s: np.ndarray,
                      mass_kg: float, stride_starts_s: np.ndarray | None = None,
                      joint_names: Sequence[str] | None = None) -> MetabolicProxies:
    """Work, Margaria cost and torque-squared effort of each joint (see the module docstring).

    Args:
        time_s: sample times, s (T,), T >= 2, strictly increasing.
        moment_nm: the person's internal joint moments, N·m (T, J) (see `person_moment`).
        velocity_rad_s: joint angular velocities, rad/s (T, J), same positive directions.
        mass_kg: body mass, kg, > 0.
        stride_starts_s: heel-strike times of a reference leg, s, strictly increasing; those
            inside the record bound the full strides. None: no strides, the whole record.
        joint_names: J unique names (default `joint0`, `joint1`, ...), used by `to_dict`.

    Raises:
        ValueError: for inconsistent shapes, non-finite values, a time or stride starts that do not
            strictly increase, mass <= 0, or bad joint names.
    """
    time = np.asarray(time_s, dtype=float)
    _check_increasing("time_s", time)
    if len(time) < 2:
        raise ValueError(f"time_s has {len(time)} sample(s); at least 2 are needed")
    moment = _as_series("moment_nm", moment_nm, len(time))
    velocity = _as_series("velocity_rad_s", velocity_rad_s, len(time))
    if moment.shape != velocity.shape:
        raise ValueError(f"moment_nm has shape {moment.shape} but velocity_rad_s "
                         f"{velocity.shape}; they must match")
    if isinstance(mass_kg, bool) or not np.isfinite(mass_kg) or mass_kg <= 0:
        raise ValueError(f"mass_kg = {mass_kg!r}; must be a finite number > 0")
    n_joints = moment.shape[1]
    if joint_names is None:
        joint_names = [f"joint{j}" for j in range(n_joints)]
    names = tuple(joint_names)
    if (len(names) != n_joints or len(set(names)) != n_joints or "total" in names
            or not all(isinstance(name, str) and name for name in names)):
        raise ValueError(f"joint_names = {names!r}; must be {n_joints} unique non-empty strings, "
                         f"none of them 'total'")
    starts = np.asarray([] if stride_starts_s is None else stride_starts_s, dtype=float)
    _check_increasing("stride_starts_s", starts)
    starts = starts[(starts >= time[0]) & (starts <= time[-1])]
    if len(starts) < 2:
        starts = starts[:0]
    window = (starts[0], starts[-1]) if len(starts) else (time[0], time[-1])

    grid, integrands = _insert_times(time, np.hstack([moment * velocity, moment**2]), starts)
    inside = (grid >= window[0]) & (grid <= window[1])
    grid, integrands = grid[inside], integrands[inside]
    positive, negative = _split_areas(grid, integrands[:, :n_joints])
    squared = (integrands[:-1, n_joints:] + integrands[1:, n_joints:]) / 2 * np.diff(grid)[:, None]
    if len(starts):
        first_interval = np.searchsorted(grid, starts[:-1])
        stride_positive = np.add.reduceat(positive, first_interval, axis=0) / mass_kg
        stride_negative = np.add.reduceat(negative, first_interval, axis=0) / mass_kg
    else:
        stride_positive = stride_negative = np.empty((0, n_joints))
    return MetabolicProxies(
        joint_names=names, mass_kg=float(mass_kg), window_s=(float(window[0]), float(window[1])),
        stride_starts_s=starts, positive_work_j=positive.sum(axis=0),
        negative_work_j=negative.sum(axis=0), stride_positive_work_j_per_kg=stride_positive,
        stride_negative_work_j_per_kg=stride_negative, torque_squared_n2m2s=squared.sum(axis=0))
