"""Seeded cohorts of simulated people, by default the study's: 12 men and 8 women, 1.70 ± 0.07 m,
67.8 ± 11.6 kg (mean ± sample SD).

`training.data` draws its dataset's people here, and `exosim sweep --subjects study` walks the same
20, so that the sweep's people are the ones the shipped estimator was trained and tested on.
"""

from __future__ import annotations

import numpy as np

from exosim.subject import BMI_RANGE_KG_PER_M2, HEIGHT_RANGE_M, MASS_RANGE_KG, Subject

STUDY_N_SUBJECTS, STUDY_N_MALE = 20, 12
STUDY_HEIGHT_M = (1.70, 0.07)
"""The study cohort's height, mean and sample SD, m."""
STUDY_MASS_KG = (67.8, 11.6)
"""The study cohort's mass, mean and sample SD, kg."""
SEX_HEIGHT_DIFFERENCE_M = 0.10
"""Men's mean height minus women's within the cohort, m. Assumed: the population difference
(~0.13 m) would leave too little within-sex spread in a cohort whose overall SD is 0.07 m."""


def _standardise(values: np.ndarray, mean: float, sd: float) -> np.ndarray:
    """`values` shifted and scaled to exactly this mean and sample SD (unchanged for one)."""
    if len(values) < 2:
        return values - values.mean() + mean
    return mean + sd * (values - values.mean()) / values.std(ddof=1)


def sample_cohort(n_subjects: int = STUDY_N_SUBJECTS, n_male: int = STUDY_N_MALE,
                  height_mean_m: float = STUDY_HEIGHT_M[0],
                  height_sd_m: float = STUDY_HEIGHT_M[1], mass_mean_kg: float = STUDY_MASS_KG[0],
                  mass_sd_kg: float = STUDY_MASS_KG[1], seed: int = 0) -> list[Subject]:
    """The seeded cohort (defaults: the study's): ids `S01`, `S02`, ...; sexes shuffled;
    gait-style seeds distinct.

    Heights: normal within each sex, men `SEX_HEIGHT_DIFFERENCE_M` taller, within-sex SD chosen
    so that the overall SD is `height_sd_m`. Masses: BMI log-normal and independent of height,
    mass = BMI × height² (heavier with height, as people are). Both are then shifted and scaled
    so that the drawn sample has exactly the configured mean and sample SD (a 20-person cohort
    then matches the study's reported figures, not only in expectation), and clipped to
    `Subject`'s valid ranges (height, mass, BMI), which can move the figures slightly.

    Raises:
        ValueError: n_subjects < 1, n_male outside [0, n_subjects], a negative seed, or a
            height SD too small for the sex difference in height.
    """
    if n_subjects < 1 or not 0 <= n_male <= n_subjects or seed < 0:
        raise ValueError(f"sample_cohort: need n_subjects >= 1, 0 <= n_male <= n_subjects and "
                         f"seed >= 0 (got {n_subjects}, {n_male}, {seed})")
    share = n_male / n_subjects
    between_variance = share * (1 - share) * SEX_HEIGHT_DIFFERENCE_M**2
    if height_sd_m**2 <= between_variance:
        raise ValueError(f"sample_cohort: height_sd_m = {height_sd_m!r} m is too small for a "
                         f"{SEX_HEIGHT_DIFFERENCE_M} m sex difference in height")
    rng = np.random.default_rng(seed)
    male = rng.permutation(np.arange(n_subjects) < n_male)
    within_sd = np.sqrt(height_sd_m**2 - between_variance)
    offset = np.where(male, 1 - share, -share) * SEX_HEIGHT_DIFFERENCE_M
    height = height_mean_m + offset + within_sd * rng.standard_normal(n_subjects)
    height = np.round(np.clip(_standardise(height, height_mean_m, height_sd_m),
                              *HEIGHT_RANGE_M), 4)  # 0.1 mm
    mass_cv = mass_sd_kg / mass_mean_kg
    height_cv = height_sd_m / height_mean_m
    bmi_sd = np.sqrt(max(mass_cv**2 - (2 * height_cv) ** 2, 0.05**2))  # of log BMI
    bmi = mass_mean_kg / height_mean_m**2 * np.exp(bmi_sd * rng.standard_normal(n_subjects))
    mass = np.round(_standardise(bmi * height**2, mass_mean_kg, mass_sd_kg), 2)
    lowest = np.ceil(100 * np.maximum(MASS_RANGE_KG[0], BMI_RANGE_KG_PER_M2[0] * height**2)) / 100
    highest = np.floor(100 * np.minimum(MASS_RANGE_KG[1], BMI_RANGE_KG_PER_M2[1] * height**2)) / 100
    mass = np.clip(mass, lowest, highest)  # 10 g steps
    seeds = rng.choice(2**31, size=n_subjects, replace=False)
    width = max(2, len(str(n_subjects)))
    return [Subject(height_m=float(h), mass_kg=float(m),
                    sex="male" if is_male else "female", name=f"S{i + 1:0{width}d}", seed=int(s))
            for i, (h, m, is_male, s) in enumerate(zip(height, mass, male, seeds, strict=True))]
