"""Reading trajectories: OpenSim `.mot`/`.sto` tables and the project's CSV (writes: `files`).

Humanoid conventions (what `read_kinematics` returns): world frame x forward, y left, z up; angles
in rad, translations in m. Coordinates (`COORDINATE_UNITS`) and their positive directions:

- `pelvis_x`, `pelvis_y`, `pelvis_z`: pelvis position along x, y, z, m.
- `pelvis_tilt`: + anterior tilt (rotation about +y); `pelvis_obliquity`: rotation about +x
  (+ = left side up); `pelvis_rotation`: rotation about +z (+ = turning to the left).
- `hip_flexion_*` + flexion, `hip_adduction_*` + adduction, `hip_rotation_*` + internal rotation,
  `knee_flexion_*` + flexion, `ankle_dorsiflexion_*` + dorsiflexion (anatomical, both sides).
- `lumbar_extension` + extension, `lumbar_bending` and `lumbar_rotation` as OpenSim's.

OpenSim ground frame: +X anterior, +Y up, +Z right, so x = X, y = -Z, z = Y. A rotation about +X
is one about +x, about +Y one about +z, about +Z one about -y. Hence (`_OPENSIM_TO_HUMANOID`):
`pelvis_tx` → `pelvis_x`, `pelvis_ty` → `pelvis_z`, `pelvis_tz` → `pelvis_y` = -tz;
`pelvis_tilt` (+ posterior, about +Z) → `pelvis_tilt` = -tilt; `pelvis_list` (about +X) →
`pelvis_obliquity` and `pelvis_rotation` (about +Y) → `pelvis_rotation`, same signs (assumed
from the axes: OpenSim's gait models rotate the pelvis about Z, X, Y in that order; subject01 is
planar and has neither); `knee_angle_*` (+ extension) → `knee_flexion_*` = -knee_angle;
`ankle_angle_*` → `ankle_dorsiflexion_*`; `subtalar_angle_*` (+ inversion, gait2392) →
`subtalar_inversion_*`; hip and lumbar coordinates keep their names and signs.

Units are checked on import (`_check_angle_units`), on every angle but `pelvis_rotation` (a
heading, which may turn any amount overground):
- an angle beyond `MAX_JOINT_ANGLE_RAD` (180 deg), which no human joint reaches, is refused; when
  the file's numbers are within it in degrees, they are degrees labelled as radians
  (`inDegrees=no`, or a CSV's `_rad` column);
- a file declaring `inDegrees=yes` whose every angle stays within ±π (its numbers, i.e. ±3.1 deg)
  while the hips move through at least `_WALKING_ROM_RAD`'s 0.4 and the knees through 0.7 (23
  and 40 deg were they radians; walking moves them through about 40 and 60 deg) is radians
  labelled as degrees, and refused. A still record in degrees passes: its joints do not sweep
  0.4 and 0.7 deg while every one stays within 3.1 deg unless it fidgets at that scale.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import butter, filtfilt

KINEMATICS_SUFFIXES = (".mot", ".sto", ".csv")
DEFAULT_REQUIRED = ("hip_flexion_l", "hip_flexion_r")
DEFAULT_CUTOFF_HZ = 6.0  # OpenSim subject01's walk_Setup_ID.xml filters its coordinates at 6 Hz

COORDINATE_UNITS: dict[str, str] = {
    "pelvis_x": "m", "pelvis_y": "m", "pelvis_z": "m",
    "pelvis_tilt": "rad", "pelvis_obliquity": "rad", "pelvis_rotation": "rad",
    **{f"{joint}_{side}": "rad" for joint in ("hip_flexion", "hip_adduction", "hip_rotation",
                                              "knee_flexion", "ankle_dorsiflexion",
                                              "subtalar_inversion")
       for side in ("l", "r")},
    "lumbar_extension": "rad", "lumbar_bending": "rad", "lumbar_rotation": "rad",
}
"""Humanoid coordinate name → SI unit; the CSV column of a coordinate is `<name>_<unit>`."""

_OPENSIM_TO_HUMANOID: dict[str, tuple[str, float]] = {
    "pelvis_tx": ("pelvis_x", 1.0), "pelvis_ty": ("pelvis_z", 1.0), "pelvis_tz": ("pelvis_y", -1.0),
    "pelvis_tilt": ("pelvis_tilt", -1.0), "pelvis_list": ("pelvis_obliquity", 1.0),
    "pelvis_rotation": ("pelvis_rotation", 1.0),
    **{f"{joint}_{side}": (f"{joint}_{side}", 1.0)
       for joint in ("hip_flexion", "hip_adduction", "hip_rotation") for side in ("l", "r")},
    **{f"knee_angle_{side}": (f"knee_flexion_{side}", -1.0) for side in ("l", "r")},
    **{f"ankle_angle_{side}": (f"ankle_dorsiflexion_{side}", 1.0) for side in ("l", "r")},
    **{f"subtalar_angle_{side}": (f"subtalar_inversion_{side}", 1.0) for side in ("l", "r")},
    "lumbar_extension": ("lumbar_extension", 1.0), "lumbar_bending": ("lumbar_bending", 1.0),
    "lumbar_rotation": ("lumbar_rotation", 1.0),
}
"""OpenSim coordinate → (humanoid coordinate, sign)."""

_HUMANOID_TO_OPENSIM = {name: os_name for os_name, (name, _) in _OPENSIM_TO_HUMANOID.items()}
MAX_JOINT_ANGLE_RAD = np.pi
"""No human joint (nor the pelvis' tilt and obliquity) turns beyond 180 deg from neutral."""
_WALKING_ROM_RAD = {"hip_flexion": 0.4, "knee_flexion": 0.7}
"""Least ranges of motion, rad, of a walking record's sagittal hips and knees (module docstring)."""
_UNIT_SUFFIXES = ("rad", "deg", "m", "mm", "cm")


def _check_series(where: str, time_name: str, columns: Mapping[str, np.ndarray],
                  may_miss: Sequence[str] = ()) -> None:
    """Require 1-D equal-length finite columns, >= 2 rows and strictly increasing `time_name`;
    the columns named in `may_miss` may also hold NaN (a missing value, e.g. the centre of
    pressure of a foot in swing), never inf."""
    if time_name not in columns:
        raise ValueError(f"{where}: no {time_name!r} column; columns are {list(columns)}")
    time = columns[time_name]
    for name, values in columns.items():
        if values.ndim != 1 or len(values) != len(time):
            raise ValueError(f"{where}: column {name!r} has shape {values.shape}; every column "
                             f"must be 1-D with the {len(time)} rows of {time_name!r}")
    if len(time) < 2:
        raise ValueError(f"{where}: {len(time)} data row(s); at least 2 are needed")
    for name in (time_name, *columns):
        values = columns[name]
        bad = np.flatnonzero(np.isinf(values) if name in may_miss else ~np.isfinite(values))
        if bad.size:
            i = bad[0]
            at = f", {time_name} = {float(time[i])!r}" if name != time_name else ""
            raise ValueError(f"{where}: column {name!r} is not finite "
                             f"({float(columns[name][i])}) at row index {i}{at}; only finite "
                             f"numbers are allowed")
    steps = np.flatnonzero(np.diff(time) <= 0)
    if steps.size:
        i = steps[0] + 1
        raise ValueError(f"{where}: {time_name!r} is not strictly increasing at row index {i}: "
                         f"{float(time[i - 1])!r} then {float(time[i])!r}")


@dataclass(frozen=True, eq=False)
class Table:
    """Columns of a `.mot`/`.sto` or CSV file, as read (no unit or sign conversion).

    Attributes:
        columns: column name → values (T,), in file order; the time column is `time` (OpenSim,
            s) or `time_s` (CSV). Validated: >= 2 rows, time finite and strictly increasing,
            no inf; NaN marks a missing value (`Kinematics` requires its coordinates finite).
        in_degrees: the OpenSim header's `inDegrees` (rotational columns in deg); False for CSV.
        header: the header's `key=value` lines (e.g. `nRows`, `inDegrees`); empty for CSV.
        path: the file read.
    """

    columns: dict[str, np.ndarray]
    in_degrees: bool
    header: dict[str, str]
    path: str

    def __post_init__(self) -> None:
        _check_series(self.path, self._time_name, self.columns,
                      may_miss=[name for name in self.columns if name != self._time_name])

    @property
    def _time_name(self) -> str:
        return "time_s" if "time_s" in self.columns else "time"

    @property
    def time_s(self) -> np.ndarray:
        """Time, s (T,)."""
        return self.columns[self._time_name]


def _lines(path: str | os.PathLike[str]) -> list[str]:
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as error:
        raise ValueError(f"{path}: not a UTF-8 text file ({error})") from None
    if not any(line.strip() for line in lines):
        raise ValueError(f"{path}: the file is empty; expected a header and data rows")
    return lines


def _column_names(path: str, line: str, lineno: int, delimiter: str | None) -> list[str]:
    names = [name.strip() for name in line.split(delimiter)]
    if "" in names:
        raise ValueError(f"{path}: line {lineno}: empty column name in {names}")
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise ValueError(f"{path}: line {lineno}: duplicate column names {duplicates}")
    return names


def _parse_rows(path: str, lines: Sequence[str], first_lineno: int, names: Sequence[str],
                delimiter: str | None) -> dict[str, np.ndarray]:
    """Numbers of the non-blank `lines` (file line numbers from `first_lineno`), one per name."""
    rows = []
    for lineno, line in enumerate(lines, start=first_lineno):
        if not line.strip():
            continue
        fields = line.split(delimiter)
        if len(fields) != len(names):
            raise ValueError(f"{path}: line {lineno} has {len(fields)} fields; expected "
                             f"{len(names)}, one per column {list(names)}")
        try:
            rows.append([float(field) for field in fields])
        except ValueError:
            k = next(k for k, field in enumerate(fields) if not _is_number(field))
            raise ValueError(f"{path}: line {lineno}, column {names[k]!r}: {fields[k].strip()!r} "
                             f"is not a number") from None
    data = np.array(rows, dtype=float).reshape(len(rows), len(names))
    return {name: data[:, k].copy() for k, name in enumerate(names)}


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_opensim_table(path: str | os.PathLike[str]) -> Table:
    """Read an OpenSim `.mot`/`.sto` file.

    Format: header lines (a title, `key=value` lines such as `version`, `nRows`, `nColumns`,
    `inDegrees=yes|no`, free text) up to a line `endheader`; then the column names (tab- or
    whitespace-separated, the first one `time`); then one row of numbers per line. `inDegrees`
    absent means no (OpenSim's default); `nRows` and `nColumns`, where given, must match the data.

    Raises:
        ValueError: naming the file, line or column and the problem, for an empty file, a missing
            `endheader` or column-name line, a bad `inDegrees`/`nRows`/`nColumns`, a row with the
            wrong number of fields, a non-number, NaN/inf, fewer than 2 rows or a time that does not
            strictly increase.
    """
    where = str(path)
    lines = _lines(path)
    end = next((i for i, line in enumerate(lines) if line.strip().lower() == "endheader"), None)
    if end is None:
        raise ValueError(f"{where}: no 'endheader' line; an OpenSim .mot/.sto file has header "
                         f"lines, then 'endheader', then the column names and the data")
    header = {}
    for line in lines[:end]:
        key, equals, value = line.partition("=")
        if equals:
            header[key.strip()] = value.strip()
    start = next((i for i in range(end + 1, len(lines)) if lines[i].strip()), None)
    if start is None:
        raise ValueError(f"{where}: no column-name line after 'endheader'")
    names = _column_names(where, lines[start], start + 1, "\t" if "\t" in lines[start] else None)
    if names[0].lower() != "time":
        raise ValueError(f"{where}: line {start + 1}: the first column is {names[0]!r}; "
                         f"OpenSim tables start with 'time'")
    names[0] = "time"
    in_degrees = header.get("inDegrees", "no").lower()
    if in_degrees not in ("yes", "no"):
        raise ValueError(f"{where}: header inDegrees={header['inDegrees']!r}; allowed: yes, no")
    columns = _parse_rows(where, lines[start + 1:], start + 2, names, None)
    for key, actual in (("nRows", len(columns["time"])), ("nColumns", len(names))):
        if key in header and header[key] != str(actual):
            raise ValueError(f"{where}: header {key}={header[key]!r} but the file has {actual} "
                             f"{'data rows' if key == 'nRows' else 'columns'} (truncated file?)")
    return Table(columns=columns, in_degrees=in_degrees == "yes", header=header, path=where)


def read_csv_table(path: str | os.PathLike[str]) -> Table:
    """Read a plain comma-separated file: the first line the column names (one must be `time_s`,
    s), then one row of numbers per line; no quoting, no comments. See `read_kinematics`.

    Raises:
        ValueError: as `read_opensim_table`, and for a missing `time_s` column.
    """
    where = str(path)
    lines = _lines(path)
    start = next(i for i, line in enumerate(lines) if line.strip())
    names = _column_names(where, lines[start], start + 1, ",")
    if "time_s" not in names:
        raise ValueError(f"{where}: no 'time_s' column (time, s) in the header line {names}")
    columns = _parse_rows(where, lines[start + 1:], start + 2, names, ",")
    return Table(columns=columns, in_degrees=False, header={}, path=where)


@dataclass(frozen=True, eq=False)
class Kinematics:
    """A trajectory of humanoid coordinates (see the module docstring for names and signs).

    Attributes:
        time_s: time, s (T,), strictly increasing.
        coordinates: humanoid coordinate → values (T,), rad or m (`COORDINATE_UNITS`); absent
            coordinates are simply missing.
        extras: any other columns (T,), e.g. moments, unconverted (OpenSim: as in the file); NaN
            where a value is missing (e.g. `exosim gait`'s centre of pressure in swing).
        source: where the data came from (a path).
    """

    time_s: np.ndarray
    coordinates: dict[str, np.ndarray]
    extras: dict[str, np.ndarray]
    source: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "time_s", np.asarray(self.time_s, dtype=float))
        for field in ("coordinates", "extras"):
            arrays = {name: np.asarray(values, dtype=float)
                      for name, values in getattr(self, field).items()}
            object.__setattr__(self, field, arrays)
        unknown = sorted(set(self.coordinates) - set(COORDINATE_UNITS))
        if unknown:
            raise ValueError(f"{self.source}: unknown coordinates {unknown}; allowed: "
                             f"{list(COORDINATE_UNITS)}")
        clashes = sorted(set(self.coordinates) & set(self.extras) | {"time_s"} & set(self.extras))
        if clashes:
            raise ValueError(f"{self.source}: names {clashes} used twice (time_s, coordinates, "
                             f"extras)")
        _check_series(self.source, "time_s",
                      {"time_s": self.time_s, **self.coordinates, **self.extras},
                      may_miss=list(self.extras))


def read_kinematics(path: str | os.PathLike[str],
                    required: Sequence[str] = DEFAULT_REQUIRED) -> Kinematics:
    """Read a trajectory and map it onto the humanoid's coordinates, in rad and m.

    Formats, by suffix:
        `.mot`, `.sto`: OpenSim coordinates (`read_opensim_table`), mapped and sign-converted as
            in the module docstring; deg → rad where `inDegrees=yes` (translations stay m).
            Columns that are not OpenSim coordinates go to `extras` unchanged.
        `.csv`: `read_csv_table` with humanoid names and units in the column names: `time_s` (s),
            `<coordinate>_rad` for angles, `pelvis_{x,y,z}_m` for translations, e.g.
            `time_s,hip_flexion_l_rad,hip_flexion_r_rad,pelvis_x_m`. Other columns (e.g.
            `hip_flexion_moment_l_nm_per_kg`) go to `extras`; a coordinate with another unit or none
            (`hip_flexion_l_deg`, `hip_flexion_l`) is an error.

    Args:
        path: the file.
        required: humanoid coordinates that must be present (default: the sagittal hips).

    Raises:
        ValueError: for another suffix, a malformed file (see `read_opensim_table`) or missing
            required coordinates (naming the columns expected and the file).
    """
    where = str(path)
    unknown = sorted(set(required) - set(COORDINATE_UNITS))
    if unknown:
        raise ValueError(f"required coordinates {unknown} are not humanoid coordinates; allowed: "
                         f"{list(COORDINATE_UNITS)}")
    suffix = Path(path).suffix.lower()
    if suffix in (".mot", ".sto"):
        table = read_opensim_table(path)
        mapped = _OPENSIM_TO_HUMANOID
        coordinates, extras = _from_opensim(table)
        expected = {name: _HUMANOID_TO_OPENSIM[name] for name in required}
    elif suffix == ".csv":
        table = read_csv_table(path)
        mapped = _CSV_COLUMNS
        coordinates, extras = _from_csv(table)
        expected = {name: f"{name}_{COORDINATE_UNITS[name]}" for name in required}
    else:
        raise ValueError(f"{where}: unsupported suffix {suffix!r}; allowed: "
                         f"{', '.join(KINEMATICS_SUFFIXES)}")
    # Coordinates must be finite; other columns may miss values. Checked under the file's names.
    time_name = table._time_name
    _check_series(where, time_name, {name: values for name, values in table.columns.items()
                                     if name == time_name or name in mapped})
    missing = [column for name, column in expected.items() if name not in coordinates]
    if missing:
        raise ValueError(f"{where}: missing required columns {missing}; the file has "
                         f"{list(table.columns)}")
    _check_angle_units(table, coordinates, suffix)
    return Kinematics(time_s=table.time_s, coordinates=coordinates, extras=extras, source=where)


def _from_opensim(table: Table) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    coordinates, extras = {}, {}
    for name, values in table.columns.items():
        if name == "time":
            continue
        if name not in _OPENSIM_TO_HUMANOID:
            extras[name] = values
            continue
        humanoid, sign = _OPENSIM_TO_HUMANOID[name]
        angular = COORDINATE_UNITS[humanoid] == "rad"
        coordinates[humanoid] = sign * (np.deg2rad(values) if angular and table.in_degrees
                                        else values)
    return coordinates, extras


def _check_angle_units(table: Table, coordinates: Mapping[str, np.ndarray], suffix: str) -> None:
    """ValueError naming the column and the likely cause when the angles' units look wrong (the
    module docstring's rules); `coordinates` in rad."""
    angles = {name: values for name, values in coordinates.items()
              if COORDINATE_UNITS[name] == "rad" and name != "pelvis_rotation"}
    if not angles:
        return
    column = {name: (_HUMANOID_TO_OPENSIM[name] if suffix != ".csv" else f"{name}_rad")
              for name in angles}
    name = max(angles, key=lambda n: np.abs(angles[n]).max())
    largest = float(np.abs(angles[name]).max())
    if largest > MAX_JOINT_ANGLE_RAD:
        if (suffix == ".csv" or not table.in_degrees) and largest <= 180:  # degrees as rad
            label, fix = (("the column names say rad", "convert them to rad") if suffix == ".csv"
                          else ("the header says inDegrees=no", "set inDegrees=yes"))
            raise ValueError(f"{table.path}: {column[name]} reaches {largest:g}, as rad "
                             f"{np.degrees(largest):.0f} deg, beyond any human joint (180 deg); "
                             f"the values look like degrees, but {label}: {fix}")
        raise ValueError(f"{table.path}: {column[name]} reaches {np.degrees(largest):.0f} deg, "
                         f"beyond any human joint (180 deg); check the file's units")
    if not table.in_degrees:
        return
    numbers = {n: np.degrees(values) for n, values in angles.items()}  # as in the file
    moves = {joint: max((np.ptp(values) for n, values in numbers.items()
                         if n.startswith(joint)), default=0.0)
             for joint in _WALKING_ROM_RAD}
    if (max(np.abs(values).max() for values in numbers.values()) <= np.pi
            and all(moves[joint] >= least for joint, least in _WALKING_ROM_RAD.items())):
        raise ValueError(f"{table.path}: the header says inDegrees=yes, but every angle stays "
                         f"within ±{np.pi:.2f} deg while the hips move through "
                         f"{moves['hip_flexion']:.2f} and the knees through "
                         f"{moves['knee_flexion']:.2f}: the values look like radians (walking "
                         f"moves them about 0.7 and 1.1 rad); set inDegrees=no")


_CSV_COLUMNS = {f"{name}_{unit}": name for name, unit in COORDINATE_UNITS.items()}
"""CSV column (humanoid name and unit) → humanoid coordinate."""


def _from_csv(table: Table) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    by_column = _CSV_COLUMNS
    wrong = {f"{name}{suffix}": name for name in COORDINATE_UNITS
             for suffix in ("", *(f"_{unit}" for unit in _UNIT_SUFFIXES))}
    coordinates, extras = {}, {}
    for column, values in table.columns.items():
        if column == "time_s":
            continue
        if column in by_column:
            coordinates[by_column[column]] = values
        elif column in wrong:
            name = wrong[column]
            raise ValueError(f"{table.path}: column {column!r}: coordinate {name!r} must be given "
                             f"as {name}_{COORDINATE_UNITS[name]!s} "
                             f"(unit {COORDINATE_UNITS[name]})")
        else:
            extras[column] = values
    return coordinates, extras


def resample_and_filter(kin: Kinematics, rate_hz: float,
                        cutoff_hz: float | None = DEFAULT_CUTOFF_HZ, order: int = 4) -> Kinematics:
    """Resample every column onto a uniform grid, then low-pass it without phase lag.

    The grid is t0 + k / rate_hz from the first sample up to the last (k = 0, 1, ...); values
    come from a not-a-knot cubic spline through the samples (`scipy.interpolate.CubicSpline`).
    Then, unless `cutoff_hz` is None, a Butterworth low-pass runs forward and backward
    (`scipy.signal.butter` + `filtfilt`; the ends are padded by point reflection over one cut-off
    period, rate_hz / cutoff_hz samples, which keeps the end values, after the line through the
    end values is subtracted, so that a steady drift passes unchanged). `order` is the total
    order of that zero-lag filter: each pass has order `order // 2` (default 4 = the gait-analysis
    "4th-order zero-lag Butterworth", 2nd order per pass). `cutoff_hz` is each pass's -3 dB
    frequency, so the gain of both passes there is 0.5 (no cut-off correction). The default 6 Hz is
    the cut-off of OpenSim subject01's inverse-dynamics set-up. Extras are filtered like the
    coordinates (all columns are treated as continuous signals); extras with missing values
    (NaN, e.g. a centre of pressure in swing) are not signals and are left out of the result.

    Args:
        kin: the trajectory.
        rate_hz: sampling rate of the result, Hz, > 0.
        cutoff_hz: low-pass cut-off, Hz, in (0, rate_hz / 2); None skips the filter.
        order: total filter order, a positive even integer.

    Raises:
        ValueError: for a bad rate, cut-off or order, or a record shorter than one sample period.
    """
    if not np.isfinite(rate_hz) or rate_hz <= 0:
        raise ValueError(f"rate_hz = {rate_hz!r}; must be a finite number > 0")
    if cutoff_hz is not None and not 0 < cutoff_hz < rate_hz / 2:
        raise ValueError(f"cutoff_hz = {cutoff_hz!r}; must lie in (0, {rate_hz / 2}) Hz, below "
                         f"the Nyquist frequency of rate_hz = {rate_hz!r}")
    if isinstance(order, bool) or not isinstance(order, int) or order <= 0 or order % 2:
        raise ValueError(f"order = {order!r}; must be a positive even integer (total order of "
                         f"the forward-backward filter)")
    t0, t1 = kin.time_s[0], kin.time_s[-1]
    n = int(np.floor((t1 - t0) * rate_hz + 1e-9)) + 1
    if n < 2:
        raise ValueError(f"{kin.source}: {t1 - t0} s is shorter than one sample period at "
                         f"{rate_hz} Hz")
    time = t0 + np.arange(n) / rate_hz
    extras = {name: values for name, values in kin.extras.items() if np.isfinite(values).all()}
    series = {**kin.coordinates, **extras}
    shape = (len(series), len(kin.time_s))
    data = np.asarray(list(series.values()), dtype=float).reshape(shape).T
    values = CubicSpline(kin.time_s, data, axis=0)(time)
    if cutoff_hz is not None:
        b, a = butter(order // 2, cutoff_hz, fs=rate_hz)
        padlen = min(int(np.ceil(rate_hz / cutoff_hz)), n - 1)
        # The line through the end values is taken out before filtering and put back after: the
        # filter's start-up transient would otherwise bend a steady drift such as an overground
        # walk's advancing pelvis_tx at the record's ends (0.7 m/s^2 at 1.2 m/s).
        trend = values[0] + np.outer((time - t0) / (time[-1] - t0), values[-1] - values[0])
        values = trend + filtfilt(b, a, values - trend, axis=0, padtype="odd", padlen=padlen)
    resampled = {name: values[:, k].copy() for k, name in enumerate(series)}
    return Kinematics(time_s=time,
                      coordinates={name: resampled[name] for name in kin.coordinates},
                      extras={name: resampled[name] for name in extras},
                      source=kin.source)
