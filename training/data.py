"""The estimation dataset: simulated subjects walking a speed protocol, seen through the encoders.

Per subject (`cohort`): the reference gait along the protocol (`exosim.gait.reference_gait`),
inverse dynamics on the no-exo model (`exosim.dynamics.inverse_dynamics`), then
- inputs: both true hip flexion angles through the encoder model (`exosim.sensors.encode`:
  noise `encoder_noise_rad`, then quantisation to 2π / 2^`encoder_bits`), velocity and
  acceleration by `exosim.sensors.differentiate` (causal 2nd-order Butterworth at
  `DERIVATIVE_CUTOFF_HZ`, then backward differences): the same filter the GMF controller runs;
- labels: the hip flexion moments, Nm/kg, smoothed as the study's "Butterworth-filtered"
  moments: 4th-order zero-lag Butterworth (2nd order forward and backward, `label_cutoff_hz`,
  6 Hz by default, the usual inverse-dynamics cut-off);
- q = [mass kg, height m] from the cohort.
The whole protocol is processed as one continuous walk (the causal filter runs through the ramps
as it would on the exo); `hold_only` then keeps only the steady holds, because the study labels
every sample with one belt speed and reports RMSE per speed, which ramp samples do not have.
The first 0.1 s of the protocol holds the differentiator's start-up transient.

Folder layout (format version `FORMAT_VERSION`):
- `manifest.json`: `format`, `format_version`, `config` (the `DatasetConfig` fields),
  `processing` (fixed constants: format version, derivative cut-off, label filter order; and
  `source_sha256`, `exosim.provenance.digest` of this module, all it imports from exosim and the
  models, so that a dataset made by other code is never taken for this code's),
  `config_hash` (SHA-256 of the canonical JSON of config and processing), `channels`, and per
  subject `id`, `file`, `sha256` (of the file), `mass_kg`, `height_m`, `sex`, `seed` (gait
  style), `n_samples`, `segments` (one per hold, or one for the whole protocol: `speed_m_s`,
  `start`, `stop` rows in the file, `start_s`, `end_s` protocol time).
- `subjects/<id>.npz` (`np.savez`, no object arrays), T = kept samples, S = segments:

  | array | shape, dtype | meaning |
  |---|---|---|
  | `time_s` | (T,) float64 | protocol time, s |
  | `speed_m_s` | (T,) float64 | belt speed, m/s |
  | `kinematics` | (T, 6) float32 | `CHANNELS`: angle rad, velocity rad/s, acceleration rad/s² |
  | `moment_nm_per_kg` | (T, 2) float32 | smoothed hip flexion moment (left, right), Nm/kg |
  | `heel_strike` | (T, 2) bool | first stance sample of the left / right foot |
  | `segments` | (S, 2) int64 | [start, stop) rows of each segment |
- `subjects/<id>.json`: sidecar written after the npz (config hash + manifest entry), so that a
  killed generation resumes with the subjects already done.

`generate` does nothing when the folder already holds a valid dataset of the same config hash.
The hash covers the code that makes the labels (`source_sha256`): after a change to the gait or
the inverse dynamics a new dataset is made beside the old one, which can then be deleted.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, fields
from io import BytesIO
from pathlib import Path

import numpy as np
from scipy.signal import butter, filtfilt
from tqdm import tqdm

from controllers.weights import CHANNELS
from exosim import provenance
from exosim.cohort import (
    SEX_HEIGHT_DIFFERENCE_M,
    STUDY_HEIGHT_M,
    STUDY_MASS_KG,
    STUDY_N_MALE,
    STUDY_N_SUBJECTS,
    sample_cohort,
)
from exosim.dynamics import inverse_dynamics
from exosim.exo import ExoSpec
from exosim.files import write_bytes_atomic, write_json_atomic
from exosim.gait import reference_gait
from exosim.model import build
from exosim.parallel import worker_pool
from exosim.protocols import SpeedProfile, make_protocol
from exosim.sensors import DERIVATIVE_CUTOFF_HZ, differentiate, encode
from exosim.subject import HEIGHT_RANGE_M, MASS_RANGE_KG, Subject
from training.windows import Recording

FORMAT = "exosim-gmf-dataset"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
SUBJECTS_DIR = "subjects"
PROTOCOLS = ("study", "short")
"""`exosim.protocols` protocols a dataset can walk."""
HIP_JOINTS = ("hip_flexion_l", "hip_flexion_r")
LABEL_FILTER_ORDER = 4
"""Total order of the zero-lag label filter (2nd order per pass)."""
_ARRAYS = {"time_s": (1, np.float64), "speed_m_s": (1, np.float64),
           "kinematics": (len(CHANNELS), np.float32), "moment_nm_per_kg": (2, np.float32),
           "heel_strike": (2, np.bool_), "segments": (2, np.int64)}
"""npz array → (columns, dtype); 1 column means a 1-D array."""
_DEFAULT_EXO = ExoSpec()


@dataclass(frozen=True)
class DatasetConfig:
    """What the dataset holds; every field enters the config hash.

    Attributes:
        n_subjects: people in the cohort.
        n_male: how many of them are male (the rest female).
        height_mean_m, height_sd_m: cohort height mean and sample SD, m (study: 1.70 ± 0.07).
        mass_mean_kg, mass_sd_kg: cohort mass mean and sample SD, kg (study: 67.8 ± 11.6).
        seed: seeds the cohort (sex, body, gait style) and the encoder noise.
        rate_hz: sample rate, Hz, in [50, 2000]; the controller must run at it.
        encoder_bits: encoder resolution, bits per turn (`ExoSpec.encoder_bits`).
        encoder_noise_rad: SD of the white encoder noise, rad (`ExoSpec.encoder_noise_rad`).
        label_cutoff_hz: cut-off of the zero-lag Butterworth that smooths the moments, Hz.
        protocol: "study" (`exosim.protocols.study()`: 28 holds of 30 s, 921 s) or "short"
            (a quick/test option: `exosim.protocols.short`, 3 speeds, 32 s; its cost
            is its three gait-cycle syntheses, ~4 s a subject).
        hold_only: keep only the steady holds (see the module docstring), else the whole walk.
    """

    n_subjects: int = STUDY_N_SUBJECTS
    n_male: int = STUDY_N_MALE
    height_mean_m: float = STUDY_HEIGHT_M[0]
    height_sd_m: float = STUDY_HEIGHT_M[1]
    mass_mean_kg: float = STUDY_MASS_KG[0]
    mass_sd_kg: float = STUDY_MASS_KG[1]
    seed: int = 0
    rate_hz: float = 100.0
    encoder_bits: int = _DEFAULT_EXO.encoder_bits
    encoder_noise_rad: float = _DEFAULT_EXO.encoder_noise_rad
    label_cutoff_hz: float = 6.0
    protocol: str = "study"
    hold_only: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):  # f.type is the annotation's text
            value = getattr(self, f.name)
            kind = {"int": int, "float": int | float, "str": str, "bool": bool}[f.type]
            if not isinstance(value, kind) or (f.type != "bool" and isinstance(value, bool)):
                raise ValueError(f"DatasetConfig.{f.name} = {value!r} must be of type {f.type}")
            if f.type == "float":  # 100 and 100.0 must give one hash
                if not math.isfinite(value):
                    raise ValueError(f"DatasetConfig.{f.name} = {value!r} must be finite")
                object.__setattr__(self, f.name, float(value))
        if self.n_subjects < 1 or not 0 <= self.n_male <= self.n_subjects or self.seed < 0:
            raise ValueError(f"DatasetConfig: need n_subjects >= 1, 0 <= n_male <= n_subjects and "
                             f"seed >= 0 (got {self.n_subjects}, {self.n_male}, {self.seed})")
        for name, allowed in (("height_mean_m", HEIGHT_RANGE_M), ("mass_mean_kg", MASS_RANGE_KG)):
            if not allowed[0] <= getattr(self, name) <= allowed[1]:
                raise ValueError(f"DatasetConfig.{name} = {getattr(self, name)!r} is outside "
                                 f"{allowed}")
        if not (self.height_sd_m > 0 and self.mass_sd_kg > 0):
            raise ValueError("DatasetConfig: height_sd_m and mass_sd_kg must be > 0")
        if not 50 <= self.rate_hz <= 2000:
            raise ValueError(f"DatasetConfig.rate_hz = {self.rate_hz!r} must lie in [50, 2000] Hz")
        if not 0 < self.label_cutoff_hz < self.rate_hz / 2:
            raise ValueError(f"DatasetConfig.label_cutoff_hz = {self.label_cutoff_hz!r} must lie "
                             f"in (0, {self.rate_hz / 2}) Hz")
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"DatasetConfig.protocol = {self.protocol!r} is not one of "
                             f"{PROTOCOLS}")
        male_share = self.n_male / self.n_subjects
        if self.height_sd_m**2 <= male_share * (1 - male_share) * SEX_HEIGHT_DIFFERENCE_M**2:
            raise ValueError(f"DatasetConfig.height_sd_m = {self.height_sd_m!r} m is too small for "
                             f"a {SEX_HEIGHT_DIFFERENCE_M} m sex difference in height")
        _ = self.exo_spec  # ExoSpec validates the encoder fields

    @property
    def exo_spec(self) -> ExoSpec:
        """The exo whose encoders the dataset models."""
        return ExoSpec(encoder_bits=self.encoder_bits, encoder_noise_rad=self.encoder_noise_rad)


def config_hash(config: DatasetConfig) -> str:
    """SHA-256 (hex) of the canonical JSON of the config and the fixed processing constants."""
    text = json.dumps({"config": asdict(config), "processing": _processing()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _processing() -> dict:
    return {"format_version": FORMAT_VERSION, "derivative_cutoff_hz": DERIVATIVE_CUTOFF_HZ,
            "label_filter_order": LABEL_FILTER_ORDER,
            "source_sha256": provenance.digest((__name__,))}


def cohort(config: DatasetConfig) -> list[Subject]:
    """The config's seeded cohort (`exosim.cohort.sample_cohort`)."""
    return sample_cohort(n_subjects=config.n_subjects, n_male=config.n_male,
                         height_mean_m=config.height_mean_m, height_sd_m=config.height_sd_m,
                         mass_mean_kg=config.mass_mean_kg, mass_sd_kg=config.mass_sd_kg,
                         seed=config.seed)


def smooth_labels(moment: np.ndarray, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """`moment` (T, k) through the zero-lag `LABEL_FILTER_ORDER` Butterworth at `cutoff_hz`.

    Ends padded by point reflection over one cut-off period (as `exosim.io.resample_and_filter`).
    """
    b, a = butter(LABEL_FILTER_ORDER // 2, cutoff_hz, fs=rate_hz)
    padlen = min(int(np.ceil(rate_hz / cutoff_hz)), len(moment) - 1)
    return filtfilt(b, a, moment, axis=0, padtype="odd", padlen=padlen)


def encoder_rng(config: DatasetConfig, index: int) -> np.random.Generator:
    """The encoder-noise generator of the cohort's `index`-th subject."""
    return np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(index,)))


def _segment_rows(protocol: SpeedProfile, rate_hz: float, n: int,
                  hold_only: bool) -> list[tuple[int, int, float]]:
    """(start, stop, speed m/s) sample ranges of the kept segments; speed NaN for the whole walk."""
    def row(time_s: float) -> int:  # first sample at or after time_s
        return min(int(np.ceil(time_s * rate_hz - 1e-6)), n)

    if not hold_only:
        return [(0, n, float("nan"))]
    return [(row(a), row(b), v) for a, b, v in protocol.holds()]


def subject_arrays(config: DatasetConfig, index: int, subject: Subject,
                   ) -> tuple[dict[str, np.ndarray], list[dict]]:
    """The npz arrays of one subject and its segment records (see the module docstring)."""
    protocol = make_protocol(config.protocol)
    trajectory = reference_gait(subject, protocol, config.rate_hz)
    result = inverse_dynamics(build(subject, scene="none"), trajectory)
    hips = [result.joint_names.index(joint) for joint in HIP_JOINTS]
    moment = smooth_labels(result.moment_nm_per_kg[:, hips], config.rate_hz,
                           config.label_cutoff_hz)
    true_angle = np.column_stack([trajectory.coordinate(joint) for joint in HIP_JOINTS])  # (T, 2)
    reading = encode(trajectory.time_s, true_angle, config.exo_spec, encoder_rng(config, index))
    kinematics = np.column_stack(differentiate(reading, config.rate_hz))  # (T, 6), CHANNELS
    kept = _segment_rows(protocol, config.rate_hz, len(trajectory), config.hold_only)
    rows = np.concatenate([np.arange(a, b) for a, b, _ in kept])
    lengths = np.array([b - a for a, b, _ in kept])
    segments = np.column_stack([np.cumsum(lengths) - lengths, np.cumsum(lengths)]).astype(np.int64)
    arrays = {"time_s": trajectory.time_s[rows], "speed_m_s": trajectory.belt_speed_m_s[rows],
              "kinematics": kinematics[rows].astype(np.float32),
              "moment_nm_per_kg": moment[rows].astype(np.float32),
              "heel_strike": trajectory.heel_strikes()[rows], "segments": segments}
    records = [{"speed_m_s": None if np.isnan(v) else v, "start": int(start), "stop": int(stop),
                "start_s": a / config.rate_hz, "end_s": b / config.rate_hz}
               for (a, b, v), (start, stop) in zip(kept, segments.tolist(), strict=True)]
    return arrays, records


def _sha256(path: Path) -> str:
    with open(path, "rb") as handle:
        return hashlib.file_digest(handle, "sha256").hexdigest()


def _generate_subject(config: DatasetConfig, index: int, subject: Subject, folder: str,
                      digest: str) -> dict:
    """Compute and write one subject's npz and sidecar; its manifest entry (a worker's job)."""
    arrays, segments = subject_arrays(config, index, subject)
    buffer = BytesIO()
    np.savez(buffer, **arrays)
    data = buffer.getvalue()
    file = f"{SUBJECTS_DIR}/{subject.name}.npz"
    entry = {"id": subject.name, "file": file, "sha256": hashlib.sha256(data).hexdigest(),
             "mass_kg": subject.mass_kg, "height_m": subject.height_m, "sex": subject.sex,
             "seed": subject.seed, "n_samples": len(arrays["time_s"]), "segments": segments}
    write_bytes_atomic(Path(folder) / file, data)
    write_json_atomic(Path(folder) / SUBJECTS_DIR / f"{subject.name}.json",
                      {"format_version": FORMAT_VERSION, "config_hash": digest, "entry": entry})
    return entry


def _finished(folder: Path, subject_id: str, digest: str) -> dict | None:
    """The manifest entry of a subject already generated for `digest`, or None."""
    try:
        sidecar = json.loads((folder / SUBJECTS_DIR / f"{subject_id}.json").read_text())
        entry = sidecar["entry"]
        done = (sidecar["format_version"] == FORMAT_VERSION and sidecar["config_hash"] == digest
                and _sha256(folder / entry["file"]) == entry["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return entry if done else None


def generate(config: DatasetConfig, folder: str | os.PathLike[str], workers: int | None = None,
             progress: bool = True) -> Dataset:
    """Generate the dataset in `folder` (one process per subject) unless it is already there.

    A folder holding a valid dataset of this config is loaded as is. Otherwise its manifest is
    removed, subjects whose sidecar has this config hash and whose file is intact are kept, the
    others are generated, the manifest is written and files of other subjects are deleted from
    `subjects/`. Do not run two generations in one folder at once.

    Args:
        workers: worker processes (default: one per core, at most one per subject to do).
        progress: show a progress bar (one step per subject).

    Raises:
        ValueError: `folder` holds other files and no dataset (nothing is changed).
    """
    folder = Path(folder)
    manifest_path = folder / MANIFEST
    others = sorted(p.name for p in folder.iterdir() if p.name != SUBJECTS_DIR) \
        if folder.is_dir() and not manifest_path.exists() else []
    if others:
        raise ValueError(f"{folder} holds {others[:5]} but no dataset ({MANIFEST}); nothing was "
                         f"changed: give a dataset folder, an empty one or a new one")
    if manifest_path.exists():
        with contextlib.suppress(ValueError):
            return load(folder, config)
        manifest_path.unlink()
    digest, subjects = config_hash(config), cohort(config)
    entries = {s.name: entry for s in subjects
               if (entry := _finished(folder, s.name, digest)) is not None}
    todo = [(i, s) for i, s in enumerate(subjects) if s.name not in entries]
    with tqdm(total=len(subjects), initial=len(entries), desc="dataset", unit="subject",
              disable=not progress) as bar:
        if todo:
            n_workers = workers or min(len(todo), os.cpu_count() or 1)
            with worker_pool(n_workers) as pool:
                futures = [pool.submit(_generate_subject, config, i, s, str(folder), digest)
                           for i, s in todo]
                try:
                    for future in as_completed(futures):
                        entry = future.result()
                        entries[entry["id"]] = entry
                        bar.update()
                except BaseException:
                    pool.shutdown(cancel_futures=True)
                    raise
    write_json_atomic(manifest_path, {
        "format": FORMAT, "format_version": FORMAT_VERSION, "config": asdict(config),
        "processing": _processing(), "config_hash": digest, "channels": list(CHANNELS),
        "subjects": [entries[s.name] for s in subjects]})
    keep = {f"{s.name}{suffix}" for s in subjects for suffix in (".npz", ".json")}
    for path in (folder / SUBJECTS_DIR).iterdir():
        if path.name not in keep and path.suffix in (".npz", ".json", ".tmp"):
            path.unlink()
    return load(folder, config)


@dataclass(frozen=True, eq=False)
class SubjectData:
    """One subject's stored arrays (see the module docstring for shapes and units).

    Attributes:
        subject: the person (mass, height, sex, gait-style seed; `name` is the id).
        segments: (S, 2) [start, stop) rows of each hold (or of the whole walk).
        segment_speeds_m_s: (S,) hold speed of each segment, NaN for a whole walk.
    """

    subject: Subject
    time_s: np.ndarray
    speed_m_s: np.ndarray
    kinematics: np.ndarray
    moment_nm_per_kg: np.ndarray
    heel_strike: np.ndarray
    segments: np.ndarray
    segment_speeds_m_s: np.ndarray


@dataclass(frozen=True, eq=False)
class Dataset:
    """A loaded, validated dataset.

    Attributes:
        folder: where it lies.
        config: what it holds.
        config_hash: `config_hash(config)`.
        subjects: per subject, in cohort order.
    """

    folder: Path
    config: DatasetConfig
    config_hash: str
    subjects: tuple[SubjectData, ...]

    @property
    def subject_ids(self) -> tuple[str, ...]:
        return tuple(s.subject.name for s in self.subjects)

    def recordings(self, subject_ids: tuple[str, ...] | list[str] | None = None,
                   ) -> list[Recording]:
        """One `Recording` per subject per stored segment: per hold with `hold_only` (constant
        speed; windows then never span a ramp or two holds), else one per subject (the whole
        walk, speed varying). Only `subject_ids` (default all), in cohort order."""
        wanted = set(self.subject_ids if subject_ids is None else subject_ids)
        unknown = wanted - set(self.subject_ids)
        if unknown:
            raise ValueError(f"unknown subject ids {sorted(unknown)}; the dataset has "
                             f"{list(self.subject_ids)}")
        return [Recording(subject_id=s.subject.name, mass_kg=s.subject.mass_kg,
                          height_m=s.subject.height_m, speed_m_s=s.speed_m_s[a:b],
                          kinematics=s.kinematics[a:b], moment_nm_per_kg=s.moment_nm_per_kg[a:b],
                          rate_hz=self.config.rate_hz)
                for s in self.subjects if s.subject.name in wanted for a, b in s.segments]


def _read_manifest(path: Path) -> dict:
    if not path.exists():
        raise ValueError(f"{path}: no dataset manifest (not generated, or generation incomplete)")
    try:
        manifest = json.loads(path.read_text())
    except ValueError as error:
        raise ValueError(f"{path}: not valid JSON ({error})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ValueError(f"{path}: not an {FORMAT} manifest")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: format version {manifest.get('format_version')!r} is not the "
                         f"known version {FORMAT_VERSION}; regenerate the dataset")
    return manifest


def _load_subject(folder: Path, entry: dict, subject: Subject) -> SubjectData:
    """Check one manifest entry against the cohort and its file; the arrays."""
    expected = {"id": subject.name, "mass_kg": subject.mass_kg, "height_m": subject.height_m,
                "sex": subject.sex, "seed": subject.seed,
                "file": f"{SUBJECTS_DIR}/{subject.name}.npz"}
    changed = {key: entry.get(key) for key, value in expected.items() if entry.get(key) != value}
    if changed:
        raise ValueError(f"{folder / MANIFEST}: subject {subject.name} has {changed}, not the "
                         f"cohort of its config: the manifest was edited")
    path = folder / entry["file"]
    if not path.exists():
        raise ValueError(f"{path}: dataset file missing")
    if _sha256(path) != entry["sha256"]:
        raise ValueError(f"{path}: dataset file corrupted (SHA-256 differs from the manifest)")
    with np.load(path, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    if set(arrays) != set(_ARRAYS):
        raise ValueError(f"{path}: arrays {sorted(arrays)}, expected {sorted(_ARRAYS)}")
    n, segments = entry["n_samples"], entry["segments"]
    for name, (columns, dtype) in _ARRAYS.items():
        rows = len(segments) if name == "segments" else n
        shape = (rows,) if columns == 1 else (rows, columns)
        if arrays[name].shape != shape or arrays[name].dtype != dtype:
            raise ValueError(f"{path}: {name} is {arrays[name].dtype} {arrays[name].shape}, "
                             f"expected {np.dtype(dtype)} {shape}")
    bounds = [[s["start"], s["stop"]] for s in segments]
    if arrays["segments"].tolist() != bounds or not bounds or bounds[-1][1] != n:
        raise ValueError(f"{path}: segments {arrays['segments'].tolist()} differ from the "
                         f"manifest's {bounds}")
    if not all(np.isfinite(arrays[k]).all() for k in ("kinematics", "moment_nm_per_kg")):
        raise ValueError(f"{path}: kinematics or moments hold non-finite values")
    speeds = np.array([np.nan if s["speed_m_s"] is None else s["speed_m_s"] for s in segments])
    for array in arrays.values():
        array.flags.writeable = False
    return SubjectData(subject=subject, segment_speeds_m_s=speeds,
                       **{k: arrays[k] for k in _ARRAYS})


def load(folder: str | os.PathLike[str], config: DatasetConfig | None = None) -> Dataset:
    """Load and validate the dataset in `folder`, optionally requiring `config`.

    Raises:
        ValueError: no or unreadable manifest, an unknown format version, a config hash other
            than `config`'s (both named) or than its own config's (edited manifest), subjects
            other than the config's cohort, a missing or corrupted file (named), arrays of other
            shapes or dtypes than documented.
    """
    folder = Path(folder)
    manifest = _read_manifest(folder / MANIFEST)
    try:
        stored = DatasetConfig(**manifest["config"])
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{folder / MANIFEST}: invalid config ({error})") from None
    digest = config_hash(stored)
    if manifest.get("config_hash") != digest:
        raise ValueError(f"{folder / MANIFEST}: recorded config hash "
                         f"{manifest.get('config_hash')} is not that of its config ({digest}): "
                         f"the manifest was edited")
    if config is not None and config_hash(config) != digest:
        raise ValueError(f"{folder}: the dataset has config hash {digest}, the requested config "
                         f"has {config_hash(config)}; regenerate (training.data.generate)")
    subjects = cohort(stored)
    entries = manifest.get("subjects")
    if not isinstance(entries, list) or len(entries) != len(subjects):
        raise ValueError(f"{folder / MANIFEST}: expected {len(subjects)} subject entries")
    try:
        loaded = tuple(_load_subject(folder, entry, subject)
                       for entry, subject in zip(entries, subjects, strict=True))
    except (KeyError, TypeError) as error:
        raise ValueError(f"{folder / MANIFEST}: malformed subject entry ({error!r})") from None
    return Dataset(folder=folder, config=stored, config_hash=digest, subjects=loaded)
