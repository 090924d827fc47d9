"""An experiment's report: the study's tables beside exosim's, plots, and how much of the moment's
between-subject variance the body parameters explain.

Files written by `write_report` (`training.experiments` documents `results.json`):
- `report.md`: test RMSE per estimator × method and R_tv, each beside the study's (`STUDY`);
  training / validation / decoding RMSEs; GMF's improvement on b1 and b2; the paired tests; the
  body-parameter analysis; per-run times.
- `rmse_vs_speed.png`, `rmse_per_subject.png`: test RMSE per belt speed and per test subject,
  mean over repeats, one line or bar group per method, one panel per estimator.
- `curves.png`: training (dashed) and validation (solid) RMSE per epoch, repeat 0.
- `moment_traces.png`: true and estimated hip moment, repeat 0 (`experiments.TRACE_S` seconds).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from exosim.files import write_figure_atomic, write_text_atomic
from training.data import Dataset
from training.models import ESTIMATORS, METHODS
from training.splits import mean_hold_cycles
from training.windows import LEFT

STUDY: dict[str, Any] = {
    "test_rmse": {  # Nm/kg, mean, sd over 5 runs (shared/method.md)
        "gru": {"b1": (0.1262, 0.0021), "b2": (0.1287, 0.0048), "gmf": (0.1180, 0.0030)},
        "fcnn": {"b1": (0.1270, 0.0029), "b2": (0.1324, 0.0048), "gmf": (0.1169, 0.0018)},
        "cnn": {"b1": (0.1231, 0.0009), "b2": (0.1270, 0.0122), "gmf": (0.1131, 0.0009)},
        "tcn": {"b1": (0.1260, 0.0011), "b2": (0.1270, 0.0037), "gmf": (0.1154, 0.0008)},
    },
    "r_tv": {"b1": 1.1142, "b2": 1.1023, "gmf": 0.8907},  # GRU
    "val_rmse": 0.0632, "train_rmse": (0.0630, 0.0014), "decode_rmse": (0.0016, 0.0017),
}
"""The study's reported figures (Zhang, Xiong et al.)."""
PHASE_POINTS = 51
PLOTS = ("rmse_vs_speed.png", "rmse_per_subject.png", "curves.png", "moment_traces.png")
_COLOURS = {"b1": "tab:blue", "b2": "tab:orange", "gmf": "tab:green", "gmf_invertible": "tab:red"}




def _explained(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Least-squares fit of the columns of y (n, k) on [1, x] (n, p): fitted values (n, k)."""
    design = np.column_stack([np.ones(len(x)), x])
    coefficients, *_ = np.linalg.lstsq(design, y, rcond=None)
    return design @ coefficients


def body_parameter_share(dataset: Dataset) -> dict[str, float | int]:
    """How much of the between-subject variation of the moment mass and height explain.

    Per subject and hold, the mean left stride cycle of the hip moment (Nm/kg, `PHASE_POINTS`
    points). Returns:
        between_subject_share: variance over subjects of those cycles (mean over holds and
            phase points) / variance of all moment samples: how much of the moment's variance
            is the person rather than phase, speed and noise.
        q_r2_in_sample: share of the between-subject variance that a linear fit on [mass,
            height] explains (R² over all holds and phase points; biased up by ~2 / (n − 1)).
        q_r2_leave_one_out: the same, each subject predicted from a fit on the others.
        n_subjects.
    """
    # (subjects, segments, points) mean left-stride hip moment cycle of each hold, Nm/kg
    cycles = mean_hold_cycles(dataset, lambda s: s.moment_nm_per_kg[:, LEFT], PHASE_POINTS)
    n = len(cycles)
    y = cycles.reshape(n, -1)  # (subjects, holds × points)
    q = np.array([[s.subject.mass_kg, s.subject.height_m] for s in dataset.subjects])
    samples = np.concatenate([s.moment_nm_per_kg[:, LEFT] for s in dataset.subjects])
    deviation = y - y.mean(0)
    between = float((deviation**2).sum())
    in_sample = 1.0 - float(((y - _explained(y, q)) ** 2).sum()) / between
    press = loo_total = 0.0
    for i in range(n):
        others = np.arange(n) != i
        design = np.column_stack([np.ones(n - 1), q[others]])
        coefficients, *_ = np.linalg.lstsq(design, y[others], rcond=None)
        press += float(((y[i] - np.concatenate(([1.0], q[i])) @ coefficients) ** 2).sum())
        loo_total += float(((y[i] - y[others].mean(0)) ** 2).sum())
    return {"between_subject_share": float(y.var(0, ddof=0).mean() / samples.var()),
            "q_r2_in_sample": in_sample, "q_r2_leave_one_out": 1.0 - press / loo_total,
            "n_subjects": n}


def _cell(summary: dict | None, digits: int = 4) -> str:
    if summary is None:
        return "–"
    sd = summary["test_rmse_sd"]
    mean = f"{summary['test_rmse_mean']:.{digits}f}"
    return mean if sd is None else f"{mean} ± {sd:.{digits}f}"


def _number(value: float | None, digits: int = 4) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _budget(budget: dict[str, int]) -> str:
    patience = budget["patience"]
    stop = f"stopping after {patience} epochs without a better validation RMSE" if patience \
        else "no early stopping"
    return (f"{budget['epochs']} epochs of {budget['max_windows']} windows ({stop}; "
            f"{budget['max_val_windows']} validation windows per epoch; final RMSEs over windows "
            f"ending every {budget['eval_stride']}th sample)")


def _ordered(models: dict[str, dict]) -> list[tuple[str, list[str]]]:
    return [(e, [m for m in METHODS if m in models[e]]) for e in ESTIMATORS if e in models]


def markdown(results: dict[str, Any], records: list[dict]) -> str:
    """report.md of an experiment."""
    models = results["models"]
    config = results["config"]
    data = results["dataset"]
    lines = [f"# exosim {results['experiment']} experiment",
             "",
             f"{len(data['train_ids'])} train + validation subjects "
             f"({', '.join(data['train_ids'])}), {len(data['test_ids'])} test subjects "
             f"({', '.join(data['test_ids'])}); dataset {data['folder']} (config "
             f"{data['config_hash'][:12]}, protocol {data['config']['protocol']}); "
             f"{config['repeats']} repeat(s), seeds {config['seed']}–"
             f"{config['seed'] + config['repeats'] - 1}; per run at most "
             f"{_budget(config['budget'])}.",
             "",
             "## Test RMSE, Nm/kg (mean ± sd over repeats): exosim / study",
             ""]
    methods_seen = [m for m in METHODS if any(m in models[e] for e in models)]
    lines += ["| estimator | " + " | ".join(methods_seen) + " |",
              "|---|" + "---|" * len(methods_seen)]
    for estimator, _ in _ordered(models):
        cells = []
        for method in methods_seen:
            study = STUDY["test_rmse"].get(estimator, {}).get(method)
            ours = _cell(models[estimator].get(method))
            cells.append(ours if study is None else f"{ours} / {study[0]:.4f} ± {study[1]:.4f}")
        lines.append(f"| {estimator.upper()} | " + " | ".join(cells) + " |")
    lines += ["", "## Overfitting ratio R_tv = (RMSE_test − RMSE_val) / RMSE_val", "",
              "| estimator | method | train RMSE | val RMSE | test RMSE | R_tv | R_tv study (GRU) "
              "| decode RMSE val / test | collapsed repeats |",
              "|---|---|---|---|---|---|---|---|---|"]
    for estimator, methods in _ordered(models):
        for method in methods:
            s = models[estimator][method]
            study = STUDY["r_tv"].get(method) if estimator == "gru" else None
            lines.append(f"| {estimator.upper()} | {method} | {_number(s['train_rmse_mean'])} | "
                         f"{_number(s['val_rmse_mean'])} | {_number(s['test_rmse_mean'])} | "
                         f"{s['r_tv']:.3f} | {_number(study, 3)} | "
                         f"{_number(s['val_decode_rmse'])} / {_number(s['decode_rmse'])} | "
                         f"{s['collapsed_runs'] or 'none'} |")
    lines += ["", f"Study (GRU): train RMSE {STUDY['train_rmse'][0]} ± {STUDY['train_rmse'][1]}, "
              f"validation about {STUDY['val_rmse']}, decoding RMSE {STUDY['decode_rmse'][0]} ± "
              f"{STUDY['decode_rmse'][1]}; GMF 6.5 % better than b1 and 8.3 % better than b2.",
              "", "## GMF's change of test RMSE against the baselines (negative: GMF better)", "",
              "| estimator | method | vs b1 | vs b2 |", "|---|---|---|---|"]
    for estimator, methods in _ordered(models):
        for method in (m for m in methods if m.startswith("gmf")):
            ours = models[estimator][method]["test_rmse_mean"]
            change = [f"{100 * (ours / models[estimator][b]['test_rmse_mean'] - 1):+.1f} %"
                      if b in models[estimator] else "–" for b in ("b1", "b2")]
            lines.append(f"| {estimator.upper()} | {method} | {change[0]} | {change[1]} |")
    lines += ["", "## Paired t-tests, Bonferroni-corrected", ""]
    if results["paired_tests"]:
        lines += ["| estimator | a | b | paired by | n | mean a − b, Nm/kg | t | p "
                  "| p Bonferroni |",
                  "|---|---|---|---|---|---|---|---|---|"]
        lines += [f"| {t['estimator'].upper()} | {t['a']} | {t['b']} | {t['unit']} | {t['n']} | "
                  f"{t['mean_difference_nm_per_kg']:+.4f} | {t['t']:.2f} | {t['p']:.3g} | "
                  f"{t['p_bonferroni']:.3g}{' *' if t['significant'] else ''} |"
                  for t in results["paired_tests"]]
        lines.append("")
        lines.append("`*`: significant at 0.05 after correction.")
    else:
        lines.append("None (fewer than two repeats or subjects, or a single method).")
    share = data["body_parameter_share"]
    lines += ["", "## How much the body parameters can explain", "",
              f"Between-subject variance of the mean stride cycles is "
              f"{100 * share['between_subject_share']:.1f} % of the moment's variance; mass "
              f"and height explain {100 * share['q_r2_in_sample']:.1f} % of it in sample and "
              f"{100 * share['q_r2_leave_one_out']:.1f} % leave-one-subject-out "
              f"({share['n_subjects']} subjects, moments in Nm/kg).",
              "", "## Runs", "", "| run | best epoch | val RMSE | test RMSE | wall time, s |",
              "|---|---|---|---|---|"]
    lines += [f"| {r['name']} | {r['best_epoch']} | {r['val_rmse']:.4f} | {r['test_rmse']:.4f} | "
              f"{r['wall_time_s']:.0f} |" for r in records]
    lines += ["", "Plots: " + ", ".join(f"`{p}`" for p in PLOTS) + "."]
    return "\n".join(lines) + "\n"


def _panels(models: dict[str, dict], width: float = 5.0) -> tuple[Figure, list]:
    estimators = [e for e, _ in _ordered(models)]
    figure = Figure(figsize=(width * len(estimators), 3.8), layout="constrained")
    axes = figure.subplots(1, len(estimators), squeeze=False)[0]
    return figure, list(zip(estimators, axes, strict=True))


def _first_repeat(records: list[dict], estimator: str, method: str) -> dict:
    return min((r for r in records if (r["estimator"], r["method"]) == (estimator, method)),
               key=lambda r: r["repeat"])


def figures(results: dict[str, Any], records: list[dict]) -> dict[str, Figure]:
    """The report's plots, file name → bare `Figure`."""
    models = results["models"]
    out = {}
    figure, panels = _panels(models)
    for estimator, ax in panels:
        for method, s in models[estimator].items():
            speeds = sorted(s["per_speed_rmse"], key=float)
            ax.plot([float(v) for v in speeds], [s["per_speed_rmse"][v] for v in speeds],
                    "o-", ms=3, color=_COLOURS[method], label=method)
        ax.set(title=f"{estimator.upper()}: test RMSE per speed", xlabel="belt speed, m/s",
               ylabel="RMSE, Nm/kg")
        ax.legend(fontsize=8)
    out["rmse_vs_speed.png"] = figure
    figure, panels = _panels(models)
    for estimator, ax in panels:
        methods = list(models[estimator])
        subjects = sorted(models[estimator][methods[0]]["per_subject_rmse"])
        width = 0.8 / len(methods)
        for k, method in enumerate(methods):
            values = [models[estimator][method]["per_subject_rmse"][s] for s in subjects]
            ax.bar(np.arange(len(subjects)) + (k - (len(methods) - 1) / 2) * width, values,
                   width, color=_COLOURS[method], label=method)
        ax.set_xticks(np.arange(len(subjects)), subjects, rotation=90, fontsize=7)
        ax.set(title=f"{estimator.upper()}: test RMSE per subject", ylabel="RMSE, Nm/kg")
        ax.legend(fontsize=8)
    out["rmse_per_subject.png"] = figure
    figure, panels = _panels(models)
    for estimator, ax in panels:
        for method in models[estimator]:
            history = _first_repeat(records, estimator, method)["history"]
            epochs = [h["epoch"] for h in history]
            ax.plot(epochs, [h["val_rmse_nm_per_kg"] for h in history], color=_COLOURS[method],
                    label=f"{method} validation")
            ax.plot(epochs, [h["train_rmse_nm_per_kg"] for h in history], "--",
                    color=_COLOURS[method], label=f"{method} training")
        ax.set(title=f"{estimator.upper()}: learning curves (repeat 0)", xlabel="epoch",
               ylabel="RMSE of M_hat, Nm/kg", yscale="log")
        ax.legend(fontsize=7, ncol=2)
    out["curves.png"] = figure
    figure, panels = _panels(models, width=6.0)
    for estimator, ax in panels:
        trace = None
        for method in models[estimator]:
            trace = _first_repeat(records, estimator, method)["trace"]
            ax.plot(trace["time_s"], trace["estimate_nm_per_kg"], color=_COLOURS[method],
                    lw=1, label=method)
        ax.plot(trace["time_s"], trace["true_nm_per_kg"], "k", lw=2, alpha=0.5, label="true")
        ax.set(title=f"{estimator.upper()}: {trace['subject']} at {trace['speed_m_s']:.2f} m/s, "
                     f"left hip (repeat 0)", xlabel="time in the hold, s",
               ylabel="hip flexion moment, Nm/kg")
        ax.legend(fontsize=8)
    out["moment_traces.png"] = figure
    return out


def write_report(results: dict[str, Any], records: list[dict], out: str | Path) -> None:
    """Writes report.md and the plots into `out`, atomically."""
    out = Path(out)
    write_text_atomic(out / "report.md", markdown(results, records))
    for name, figure in figures(results, records).items():
        write_figure_atomic(out / name, figure)
