"""The study's subject split (t-SNE of hip angles, two groups of equal size) and subject k-folds.

Features (`hip_angle_features`): one vector per subject, the mean stride cycle of both encoder
hip angles (left heel strike to left heel strike, `N_PHASE_POINTS` points, mean over the
strides of a hold) at every hold of the protocol, concatenated in protocol order, rad. Averaging
over strides keeps what is typical of the person (offsets, amplitudes, timing, cadence) and drops
stride-to-stride and encoder noise; taking every speed keeps how the person's gait changes with
speed. Raw samples would mostly separate gait phases and speeds, not people.

Split (`tsne_split`): t-SNE (scikit-learn, exact gradient, PCA initialisation, seeded) embeds
the subjects in 2-D; 2-means on the embedding (seeded) gives two centroids; then a balanced
2-means, alternating "the ⌈n/2⌉ subjects nearest centroid 0 relative to centroid 1 form group 0"
(the assignment with the least summed squared distance for those group sizes) with centroid
updates until the groups stop changing, gives exactly n/2 subjects each (10/10 for the study).
Train + validation = the group holding the first subject id in sorted order, test = the other.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from io import BytesIO

import numpy as np
from matplotlib.figure import Figure
from sklearn.cluster import KMeans
from sklearn.manifold import TSNE

from exosim.files import write_bytes_atomic
from exosim.strides import normalise, stride_windows
from training.data import Dataset, SubjectData
from training.windows import LEFT, leave_subjects_out_folds

__all__ = ["DEFAULT_PERPLEXITY", "N_PHASE_POINTS", "SubjectSplit", "embedding_figure",
           "hip_angle_features", "leave_subjects_out_folds", "mean_hold_cycles", "study_split",
           "tsne_split"]

N_PHASE_POINTS = 51
"""Points per mean stride cycle, 0-100 % in 2 % steps."""
MIN_SUBJECTS = 2
"""Fewest people `tsne_split` divides (one per group)."""
DEFAULT_PERPLEXITY = 5.0
"""t-SNE perplexity for a 20-subject cohort; capped at (n - 1) / 3 for smaller ones."""
_MAX_BALANCE_ITERATIONS = 100


@dataclass(frozen=True, eq=False)
class SubjectSplit:
    """Two groups of subjects from a 2-D embedding.

    Attributes:
        subject_ids: (n,) every subject, in the order of `embedding`.
        embedding: (n, 2) t-SNE coordinates (arbitrary units).
        train_ids: train + validation subjects, sorted.
        test_ids: test subjects, sorted.
        seed: seed of t-SNE and 2-means.
    """

    subject_ids: tuple[str, ...]
    embedding: np.ndarray
    train_ids: tuple[str, ...]
    test_ids: tuple[str, ...]
    seed: int


def mean_hold_cycles(dataset: Dataset, values: Callable[[SubjectData], np.ndarray],
                     points: int) -> np.ndarray:
    """(n_subjects, n_holds, points, ...) the mean left-stride cycle of `values(subject)`
    (T, ...) over each hold (segment) of each subject.

    Raises:
        ValueError: a segment with no complete left stride.
    """
    cycles = []
    for s in dataset.subjects:
        series = values(s)
        per_hold = []
        for a, b in s.segments:
            strides = stride_windows(s.heel_strike[a:b, LEFT])
            if not strides:
                raise ValueError(f"subject {s.subject.name}: rows {a}-{b} hold no complete stride")
            per_hold.append(normalise(series[a:b], strides, points).mean(axis=0))
        cycles.append(per_hold)
    return np.array(cycles)


def hip_angle_features(dataset: Dataset, points: int = N_PHASE_POINTS) -> np.ndarray:
    """(n_subjects, n_holds × points × 2) mean hip-angle cycles, rad (see the module docstring).

    Raises:
        ValueError: a segment with no complete left stride.
    """
    cycles = mean_hold_cycles(dataset, lambda s: s.kinematics[:, :2], points)  # encoder angles
    return cycles.reshape(len(cycles), -1)


def _balanced_two_means(points: np.ndarray, seed: int) -> np.ndarray:
    """(n,) bool, True for group 0 (⌈n/2⌉ points), from seeded 2-means made balanced."""
    n = len(points)
    centroids = KMeans(n_clusters=2, n_init=10, random_state=seed).fit(points).cluster_centers_
    group = np.zeros(n, dtype=bool)
    for _ in range(_MAX_BALANCE_ITERATIONS):
        squared = ((points[:, None, :] - centroids[None]) ** 2).sum(-1)  # (n, 2)
        new = np.zeros(n, dtype=bool)
        new[np.argsort(squared[:, 0] - squared[:, 1], kind="stable")[:n - n // 2]] = True
        if np.array_equal(new, group):
            break
        group = new
        centroids = np.stack([points[group].mean(0), points[~group].mean(0)])
    return group


def tsne_split(features: np.ndarray, subject_ids: tuple[str, ...] | list[str], seed: int = 0,
               perplexity: float = DEFAULT_PERPLEXITY) -> SubjectSplit:
    """Split subjects by t-SNE of their `features` (n, d) and a balanced 2-means (module doc)."""
    ids = tuple(subject_ids)
    features = np.asarray(features, dtype=float)
    if len(ids) < MIN_SUBJECTS or features.shape[0] != len(ids) or len(set(ids)) != len(ids):
        raise ValueError(f"need (n, d) features for n >= {MIN_SUBJECTS} distinct subjects; got "
                         f"features {features.shape} for {len(ids)} ids ({len(set(ids))} "
                         f"distinct)")
    tsne = TSNE(n_components=2, perplexity=min(perplexity, (len(ids) - 1) / 3), init="pca",
                method="exact", random_state=seed)
    embedding = tsne.fit_transform(features)  # (n, 2)
    group = _balanced_two_means(embedding, seed)
    if not group[ids.index(min(ids))]:
        group = ~group
    return SubjectSplit(subject_ids=ids, embedding=embedding,
                        train_ids=tuple(sorted(np.asarray(ids)[group].tolist())),
                        test_ids=tuple(sorted(np.asarray(ids)[~group].tolist())), seed=seed)


def study_split(dataset: Dataset, seed: int = 0,
                perplexity: float = DEFAULT_PERPLEXITY) -> SubjectSplit:
    """The study's split of `dataset`'s subjects: `tsne_split` of `hip_angle_features`."""
    return tsne_split(hip_angle_features(dataset), dataset.subject_ids, seed, perplexity)


def embedding_figure(split: SubjectSplit, path: str | os.PathLike[str] | None = None) -> Figure:
    """The embedding, one labelled point per subject, coloured by group; saved atomically as
    PNG to `path` when given. A bare `Figure` (no pyplot state)."""
    figure = Figure(figsize=(5.5, 4.5), layout="constrained")
    ax = figure.add_subplot()
    train = np.isin(split.subject_ids, split.train_ids)
    for mask, label, colour in ((train, "train + validation", "tab:blue"),
                                (~train, "test", "tab:orange")):
        ax.scatter(*split.embedding[mask].T, color=colour, label=f"{label} ({mask.sum()})")
    for subject_id, (x, y) in zip(split.subject_ids, split.embedding, strict=True):
        ax.annotate(subject_id, (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7)
    ax.set(title=f"t-SNE of mean hip-angle cycles (seed {split.seed})", xlabel="t-SNE 1",
           ylabel="t-SNE 2")
    ax.legend(loc="best", fontsize=8)
    if path is not None:
        buffer = BytesIO()
        figure.savefig(buffer, format="png", dpi=120)
        write_bytes_atomic(path, buffer.getvalue())
    return figure
