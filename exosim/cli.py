"""The `exosim` command. Each subcommand is a small function that wires the core together.

This is the one module of `exosim` that imports `controllers` and `training` (the rest of the
core finds controllers through the registry, `exosim.control`, and never imports training).
Defaults come from the config dataclasses (`SimConfig`, `SweepConfig`, `SearchConfig`,
`DEFAULT_SUBJECT`), so the help text shows what a run actually uses. Imports are at the top but
for `training` and `bench`, which pull in torch (about 2 s): they are imported by the commands
that need them, so that every other command starts at once.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable
from importlib.metadata import version
from pathlib import Path

import numpy as np
from tabulate import tabulate

import exosim.envs  # noqa: F401  first: picks MUJOCO_GL before mujoco is imported
from controllers.gmf import DEFAULT_WEIGHTS
from controllers.midlevel import AssistanceParams
from exosim import validation, validation_report
from exosim.dynamics import inverse_dynamics
from exosim.envs.check import check
from exosim.exo import ExoSpec
from exosim.files import (
    check_outputs,
    figure_format,
    write_csv_atomic,
    write_json_atomic,
    write_text_atomic,
)
from exosim.gait import reference_gait
from exosim.gait_figure import gait_cycle_figure
from exosim.gait_tables import gait_columns, gait_summary
from exosim.io import read_kinematics
from exosim.measured import (
    DEFAULT_GRF_MAP,
    GRF_STANCE_N,
    parse_grf_map,
    read_ground_forces,
    trajectory_from_kinematics,
)
from exosim.metabolics import PROXY_JOINTS
from exosim.model import SIDES, build, standing_summary
from exosim.protocols import (
    FIXED_PROTOCOLS,
    PROTOCOLS,
    SPEED_RANGE_M_S,
    SpeedProfile,
    make_protocol,
    start_stop,
)
from exosim.recording import check_path, record
from exosim.runs import search_report, sweep_report
from exosim.runs.executors import EXECUTORS, make_executor
from exosim.runs.search import (
    SPACES,
    SearchConfig,
    check_on_ticks,
    parse_values,
    run_search,
)
from exosim.runs.sweep import (
    DEFAULT_SPEEDS,
    SweepConfig,
    parse_speeds,
    resolve_subjects,
    run_sweep,
)
from exosim.sim import CONDITIONS, SimConfig, simulate
from exosim.sim.config import ASSIST_ON
from exosim.sim.faults import FAULT_KINDS, Fault
from exosim.subject import DEFAULT_SUBJECT, SEXES, Subject

_SIM = SimConfig()
_SWEEP_SECONDS = SweepConfig.seconds
_SEARCH = SearchConfig
_MID_LEVEL = AssistanceParams()


def _add_subject_args(parser: argparse.ArgumentParser) -> None:
    subject = DEFAULT_SUBJECT
    parser.add_argument("--height", type=float, default=subject.height_m,
                        help=f"standing height, m (default {subject.height_m:g})")
    parser.add_argument("--mass", type=float, default=subject.mass_kg,
                        help=f"body mass, kg (default {subject.mass_kg:g})")
    parser.add_argument("--sex", choices=SEXES, default=subject.sex)
    parser.add_argument("--seed", type=int, default=subject.seed, help="seed of the gait style")


def _add_run_args(parser: argparse.ArgumentParser) -> None:
    """The options that pick one closed-loop run (`exosim.sim.SimConfig`)."""
    parser.add_argument("--speed", type=float, default=_SIM.speed_m_s,
                        help=f"belt speed, m/s, in [{SPEED_RANGE_M_S[0]}, {SPEED_RANGE_M_S[1]}] "
                             f"(default {_SIM.speed_m_s:g}); the held speed of start-stop; "
                             f"ignored by study")
    parser.add_argument("--seconds", type=float, default=_SIM.seconds,
                        help="duration of the constant-speed run (and the hold of start-stop), "
                             f"s (default {_SIM.seconds:g})")
    parser.add_argument("--protocol", choices=PROTOCOLS, default=_SIM.protocol,
                        help=f"speed protocol (default {_SIM.protocol})")
    parser.add_argument("--condition", choices=CONDITIONS, default=_SIM.condition,
                        help=f"{', '.join(CONDITIONS)} (default {_SIM.condition}; assist-off: "
                             f"exo worn, no torque)")
    parser.add_argument("--controller", default=None,
                        help=f"assist-on controller: {_SIM.controller} (default, shipped "
                             f"weights), oracle, dof, phase, or any registered name")


def _names(text: str, option: str, allowed: tuple[str, ...], refusal: str) -> tuple[str, ...]:
    """The comma-separated names of `text`; ValueError naming those not in `allowed`."""
    names = tuple(name.strip() for name in text.split(","))
    unknown = [name for name in names if name not in allowed]
    if unknown:
        raise ValueError(f"{option} {text!r}: {unknown} {refusal} {', '.join(allowed)}")
    return names


def _subject(args: argparse.Namespace) -> Subject:
    return Subject(height_m=args.height, mass_kg=args.mass, sex=args.sex, seed=args.seed)


def cmd_model(args: argparse.Namespace) -> None:
    """Prints the subject model's summary; optionally writes its self-contained MJCF."""
    check_outputs(files={"--out": args.out})
    subject = _subject(args)
    built = build(subject, exo=None if args.no_exo else ExoSpec())
    summary = standing_summary(built)
    rows = [(name, f"{mass:.3f}", f"{length:.3f}")
            for name, (mass, length) in summary.segments.items()]
    print(f"Subject {subject.label}: {subject.height_m:.3f} m, {subject.mass_kg:.1f} kg, "
          f"{subject.sex}, BMI {subject.bmi:.1f} kg/m²")
    print(tabulate(rows, headers=("segment", "mass_kg", "length_m"), tablefmt="github"))
    totals = [
        ("person mass, kg", f"{summary.person_mass_kg - summary.exo_mass_kg:.3f}"),
        ("exo mass, kg", f"{summary.exo_mass_kg:.3f}"),
        ("person + exo (pelvis subtree), kg", f"{summary.person_mass_kg:.3f}"),
        ("standing height, m", f"{summary.standing_height_m:.3f}"),
        ("CoM height, m", f"{summary.com_height_m:.3f} "
                          f"({summary.com_height_m / summary.standing_height_m:.3f} of height)"),
        ("exo peak torque, Nm", f"±{summary.exo_peak_torque_nm:.1f}"),
        ("bodies / dofs / actuators", f"{built.model.nbody} / {built.model.nv} / "
                                      f"{built.model.nu}"),
    ]
    print(tabulate(totals, tablefmt="plain"))
    if args.out:
        write_text_atomic(args.out, built.to_xml())
        print(f"wrote {args.out}")


_RESIDUAL_TARGETS = (("residual_force_rms_bw", "residual force RMS, BW", 0.05, ".2e"),
                     ("residual_moment_rms_nm_per_kg", "residual moment RMS, Nm/kg", 0.05, ".4f"))
"""The pelvis residuals of inverse dynamics: (`gait_summary` key, label, target, format); the
targets are those of `tests/test_dynamics.py` (docs/validation.md)."""


def _residual_rows(summary: dict[str, float]) -> tuple[list[tuple[str, str]], bool]:
    """The summary's residual rows, each above its target flagged, and whether any was."""
    rows, above = [], False
    for key, label, target, form in _RESIDUAL_TARGETS:
        flagged = summary[key] > target
        above |= flagged
        rows.append((label, f"{summary[key]:{form}}"
                            + (f" (above the target {target:g})" if flagged else "")))
    return rows, above


_GAIT_RATE_RANGE_HZ = (100.0, 2000.0)
_GAIT_DEFAULT_SPEED_M_S = 1.25
_GAIT_DEFAULT_SECONDS = 10.0


def _gait_protocol(args: argparse.Namespace) -> SpeedProfile:
    """The speed protocol `exosim gait` asked for; every argument checked before any work."""
    low, high = _GAIT_RATE_RANGE_HZ
    if not low <= args.rate <= high:  # also rejects NaN
        raise ValueError(f"--rate {args.rate:g} Hz is outside the allowed range [{low:g}, "
                         f"{high:g}] Hz")
    speed = _GAIT_DEFAULT_SPEED_M_S if args.speed is None else args.speed
    if not SPEED_RANGE_M_S[0] <= speed <= SPEED_RANGE_M_S[1]:
        raise ValueError(f"--speed {speed:g} m/s is outside the allowed range "
                         f"[{SPEED_RANGE_M_S[0]}, {SPEED_RANGE_M_S[1]}] m/s")
    seconds = _GAIT_DEFAULT_SECONDS if args.seconds is None else args.seconds
    if not seconds * args.rate >= 2:  # also rejects NaN
        raise ValueError(f"--seconds {seconds:g} must be positive and give at least 2 samples "
                         f"at {args.rate:g} Hz")
    check_outputs(files={"--out": args.out, "--plot": args.plot})
    if args.plot is not None:
        figure_format(args.plot, "--plot")
    ignored = {"study": ("--speed", "--seconds"), "short": ("--speed", "--seconds"),
               "start-stop": ("--seconds",)}
    for option in ignored.get(args.protocol, ()):
        if getattr(args, option[2:]) is not None:
            print(f"exosim gait: warning: {option} is ignored by --protocol {args.protocol}",
                  file=sys.stderr)
    if args.protocol in FIXED_PROTOCOLS:
        return make_protocol(args.protocol)
    if args.protocol == "start-stop":
        return start_stop(speed)
    return make_protocol("constant", speed_m_s=speed, duration_s=seconds)


def cmd_gait(args: argparse.Namespace) -> None:
    """Reference gait along a protocol, its inverse dynamics: CSV, optional plot, summary."""
    protocol = _gait_protocol(args)
    subject = _subject(args)
    speeds = sorted({float(v) for v in protocol.speeds_m_s if v > 0})
    listed = ", ".join(f"{v:.2f}" for v in speeds) + " m/s" if len(speeds) <= 4 else (
        f"{speeds[0]:.2f}-{speeds[-1]:.2f} m/s ({len(speeds)} speeds)")
    print(f"synthesising {len(speeds)} gait cycle(s) at {listed}, then "
          f"{protocol.duration_s:g} s of gait at {args.rate:g} Hz ...", file=sys.stderr,
          flush=True)
    trajectory = reference_gait(subject, protocol, rate_hz=args.rate)
    result = inverse_dynamics(build(subject, exo=None, scene="none"), trajectory)
    columns = gait_columns(trajectory, result)
    summary = gait_summary(trajectory, result)
    if args.plot and not summary["n_strides"]:
        raise ValueError("--plot needs at least one complete left stride; give more --seconds")
    write_csv_atomic(args.out, columns, float_format="%.9g")
    if args.plot:
        gait_cycle_figure(trajectory, result, args.plot)

    def at(key: str) -> str:
        return f"{summary[key + '_nm_per_kg']:+.3f} at {summary[key + '_pct']:.0f} %"

    rows = [
        ("protocol", f"{protocol.name}, {protocol.duration_s:g} s"),
        ("hold speed(s)", listed),
        ("complete left strides", f"{summary['n_strides']:.0f}"),
        ("peak hip extension moment, Nm/kg (mean stride)", at("hip_extension_moment_peak")),
        ("peak hip flexion moment, Nm/kg (mean stride)", at("hip_flexion_moment_peak")),
        ("vertical GRF peak 1 / valley / peak 2, BW",
         f"{summary['grf_vertical_peak1_bw']:.3f} / {summary['grf_vertical_valley_bw']:.3f} / "
         f"{summary['grf_vertical_peak2_bw']:.3f}"),
        *_residual_rows(summary)[0],
        (f"metabolic proxy (positive work, {len(PROXY_JOINTS)} sagittal joints), W/kg",
         f"{summary['metabolic_proxy_w_per_kg']:.3f}"),
    ]
    print(f"Subject {subject.label}, style seed {subject.seed}")
    print(tabulate(rows, headers=("quantity", "value"), tablefmt="github"))
    print(f"wrote {args.out} ({len(trajectory)} rows at {args.rate:g} Hz, {len(columns)} columns)")
    if args.plot:
        print(f"wrote {args.plot}")


def cmd_id(args: argparse.Namespace) -> None:
    """Inverse dynamics of recorded kinematics: summary, optionally the gait columns as CSV."""
    check_outputs(files={"--out": args.out}, inputs={"--kinematics": args.kinematics,
                                                     "--grf": args.grf})
    subject = Subject(height_m=args.height, mass_kg=args.mass, sex=args.sex,
                      name=args.kinematics.stem)
    if args.grf_map is not None and args.grf is None:
        raise ValueError(f"--grf-map {args.grf_map} names the columns of a --grf file; give one")
    grf_map = DEFAULT_GRF_MAP if args.grf_map is None else parse_grf_map(args.grf_map)
    grf = None if args.grf is None else read_ground_forces(args.grf, grf_map)
    trajectory = trajectory_from_kinematics(read_kinematics(args.kinematics), subject,
                                            rate_hz=args.rate, cutoff_hz=args.cutoff, grf=grf)
    result = inverse_dynamics(build(subject, exo=None, scene="none"), trajectory, grf)
    columns = gait_columns(trajectory, result)
    summary = gait_summary(trajectory, result)
    info = trajectory.info
    rows = [("duration, s", f"{trajectory.time_s[-1] - trajectory.time_s[0]:.3f} "
                            f"({len(trajectory)} samples at {args.rate:g} Hz, "
                            f"low-pass {args.cutoff:g} Hz)"),
            ("belt speed (stance feet), m/s", f"{info['belt_speed_m_s']:.3f}"),
            ("ground forces", "estimated from the kinematics" if grf is None else
             f"measured ({args.grf}), stance > {GRF_STANCE_N:g} N; CoPs shifted "
             f"{1000 * result.cop_shift_m[0]:+.0f} / {1000 * result.cop_shift_m[1]:+.0f} mm "
             f"(x / y) onto the model"),
            ("coordinates not in the file (set to 0)", ", ".join(info["missing"]) or "none")]
    for k, side in enumerate(SIDES):
        strides = ~np.isnan(trajectory.phase[:, k])  # samples of complete strides
        if strides.any():
            rows.append((f"{side}: complete strides (stance fraction)",
                         f"{info['strides'][side]} ({info['stance_fraction'][side]:.2f})"))
        else:  # a single step: its peaks
            rows.append((f"{side}: complete strides", "0 (peaks over the whole record)"))
            strides[:] = True
        hip = columns[f"hip_flexion_moment_{side}_nm_per_kg"][strides]
        grf = columns[f"grf_vertical_{side}_bw"][strides]
        rows += [(f"{side}: hip moment peaks extension / flexion, Nm/kg",
                  f"{hip.min():+.3f} / {hip.max():+.3f}"),
                 (f"{side}: vertical GRF peak, BW", f"{grf.max():.3f}")]
    residuals, above = _residual_rows(summary)
    rows += residuals
    print(f"Recorded kinematics {args.kinematics} on subject {subject.label}")
    if info["ignored"]:
        print(f"ignored columns (no coordinate of exosim's model): {', '.join(info['ignored'])}")
    print(tabulate(rows, headers=("quantity (peaks over complete strides)", "value"),
                   tablefmt="github"))
    if above:
        print("note: residuals above their targets mean the recorded motion and the ground "
              "forces do not balance on this model: a planar record (the coordinates set to 0 "
              "above) or another model's segment masses leave moments no foot force can make, "
              "and the joint moments carry part of them")
    if args.out:
        write_csv_atomic(args.out, columns, float_format="%.9g")
        print(f"wrote {args.out} ({len(trajectory)} rows, {len(columns)} columns)")


def _validation_subjects(spec: str) -> tuple[Subject, ...]:
    """`--subjects` of `exosim validate gait`: "extremes" (`validation.PEOPLE`) or what
    `exosim sweep --subjects` takes."""
    return tuple(validation.PEOPLE.values()) if spec == "extremes" else resolve_subjects(spec)


def cmd_validate(args: argparse.Namespace) -> None:
    """The reference gait's kinetics against every reference, per speed (exosim.validation)."""
    speeds = parse_speeds(args.speeds)
    subjects = _validation_subjects(args.subjects)
    check_outputs(folders={"--out": args.out})
    print(f"validating {len(subjects)} person(s) at {len(speeds)} speed(s) ...", file=sys.stderr,
          flush=True)
    checks = validation.check_speeds(subjects, speeds, seconds=args.seconds, rate_hz=args.rate,
                                     progress=True)
    print(validation_report.write_report(checks, speeds, args.out))
    print(f"wrote {args.out}/summary.md, matches.csv, speeds.csv and gait_<speed>.png",
          file=sys.stderr)


def cmd_bench(args: argparse.Namespace) -> None:
    """Runs the benchmark suites, prints a table and writes bench.json."""
    from bench import SUITES  # imports torch (see the module docstring)

    unknown = sorted(set(args.only or ()) - set(SUITES))
    if unknown:
        raise ValueError(f"--only {', '.join(unknown)}: unknown suite; known: {sorted(SUITES)}")
    check_outputs(files={"--out": args.out})
    results: dict[str, float] = {}
    for name, suite in SUITES.items():
        if args.only and name not in args.only:
            continue
        print(f"running {name} ...", file=sys.stderr, flush=True)
        results.update(suite(args.quick))
    print(tabulate([(k, f"{v:.6g}") for k, v in results.items()], headers=("name", "value"),
                   tablefmt="github"))
    write_json_atomic(args.out, results)
    print(f"wrote {args.out}")


def cmd_dataset(args: argparse.Namespace) -> None:
    """Generates (or reuses) the simulated GMF dataset and its t-SNE subject split."""
    from training.data import DatasetConfig, generate  # imports torch
    from training.splits import MIN_SUBJECTS, embedding_figure, study_split

    if args.subjects < MIN_SUBJECTS:
        raise ValueError(f"--subjects {args.subjects}: the t-SNE subject split needs at least "
                         f"{MIN_SUBJECTS} people")
    check_outputs(folders={"--out": args.out})
    config = DatasetConfig(n_subjects=args.subjects, n_male=round(args.subjects * 0.6),
                           seed=args.seed, protocol=args.protocol)
    dataset = generate(config, args.out, workers=args.workers)
    split = study_split(dataset, seed=args.seed)
    embedding_figure(split, args.out / "split.png")
    rows = [(s.subject.name, s.subject.sex, f"{s.subject.height_m:.3f}",
             f"{s.subject.mass_kg:.1f}", len(s.time_s),
             "train" if s.subject.name in split.train_ids else "test")
            for s in dataset.subjects]
    print(tabulate(rows, headers=("subject", "sex", "height_m", "mass_kg", "samples", "group"),
                   tablefmt="github"))
    print(f"dataset {args.out} (config {dataset.config_hash[:12]}), split plot "
          f"{args.out / 'split.png'}")


def cmd_train(args: argparse.Namespace) -> None:
    """Runs (or resumes) one of the study's experiments: results.json, report.md, plots."""
    from training.experiments import (  # imports torch
        experiment_config,
        prepare_dataset,
        run_experiment,
    )

    check_outputs(folders={"--data": args.data, "--out": args.out})
    config = experiment_config(args.experiment, args.repeats, args.quick, args.seed,
                               tuple(args.methods) if args.methods else None, args.device,
                               args.folds, args.fold)
    dataset = prepare_dataset(args.data, args.quick)
    results = run_experiment(config, dataset, args.out)
    rows = [(estimator, method, f"{s['test_rmse_mean']:.4f}",
             "–" if s["test_rmse_sd"] is None else f"{s['test_rmse_sd']:.4f}",
             f"{s['val_rmse_mean']:.4f}", f"{s['r_tv']:.3f}",
             "–" if s["decode_rmse"] is None else f"{s['decode_rmse']:.4f}")
            for estimator, methods in results["models"].items() for method, s in methods.items()]
    print(tabulate(rows, headers=("estimator", "method", "test_rmse_nm_per_kg", "sd",
                                  "val_rmse_nm_per_kg", "r_tv", "decode_rmse_nm_per_kg"),
                   tablefmt="github"))
    print(f"wrote {args.out / 'results.json'}, {args.out / 'report.md'} and plots "
          f"({results['wall_time_s']:.0f} s)")


def cmd_estimate(args: argparse.Namespace) -> None:
    """Hip moments estimated from recorded kinematics by trained weights; RMSE when known."""
    check_outputs(files={"the metrics (--out as .json)": args.out.with_suffix(".json"),
                         "--out": args.out},
                  inputs={"--kinematics": args.kinematics, "--weights": args.weights})
    from training.estimate import estimate, write_estimate  # imports torch

    result = estimate(read_kinematics(args.kinematics), args.mass, args.height,
                      args.weights or DEFAULT_WEIGHTS)
    metrics_path = write_estimate(result, args.out)
    if result.metrics:
        print(tabulate([(k, f"{v:.4f}" if isinstance(v, float) else v)
                        for k, v in result.metrics.items()], headers=("metric", "value"),
                       tablefmt="github"))
    print(f"wrote {args.out} ({len(result.time_s)} rows)"
          + (f" and {metrics_path}" if metrics_path else ""))


_RECORD_METRICS = ("metabolic_proxy_w_per_kg", "hip_positive_work_j_per_kg_per_stride",
                   "peak_assist_stance_nm", "peak_assist_swing_nm", "moment_rmse_nm_per_kg",
                   "support_force_rms_bw")


def cmd_record(args: argparse.Namespace) -> None:
    """Simulates one run and writes it as a Rerun recording (.rrd)."""
    check_path(args.out)
    config = SimConfig(subject=_subject(args), protocol=args.protocol, speed_m_s=args.speed,
                       seconds=args.seconds, condition=args.condition,
                       controller=args.controller or _SIM.controller)
    print(f"simulating {config.protocol} {config.speed_m_s:g} m/s, {config.condition}"
          + (f" ({config.controller})" if config.condition == ASSIST_ON else "") + " ...",
          file=sys.stderr, flush=True)
    result = simulate(config, progress=True)
    path = record(result, args.out)
    rows = [("status", result.status + (f": {result.error}" if result.error else "")),
            ("simulated, s", f"{len(result.time_s) / config.control_rate_hz:g}"),
            *((key, f"{result.metrics[key]:.4g}") for key in _RECORD_METRICS)]
    print(tabulate(rows, headers=("quantity", "value"), tablefmt="github"))
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, {len(result.time_s)} frames); "
          f"open it with: rerun {path}")
    if result.status != "ok":
        raise SystemExit(1)


_SIMULATE_OPTIONS = {"gain_k": "--k", "delay_s": "--delta", "kappa_nm": "--kappa"}
"""Controller parameter -> `exosim simulate` option (`controllers.midlevel.AssistanceParams` for
gmf and oracle, `controllers.dof.DelayedOutputFeedback` for dof)."""


def _simulate_params(args: argparse.Namespace, controller: str) -> tuple[tuple[str, float], ...]:
    """Controller parameters from --k, --delta and --kappa, checked against the controller
    (the parameters each controller's search takes, `SPACES`)."""
    takes = (SPACES[controller].gain_param, "delay_s") if controller in SPACES else ()
    given = {name: getattr(args, option[2:]) for name, option in _SIMULATE_OPTIONS.items()}
    for name, value in given.items():
        if value is not None and name not in takes:
            raise ValueError(f"{_SIMULATE_OPTIONS[name]} does not apply to --controller "
                             f"{controller}")
    if given["delay_s"] is not None:
        check_on_ticks("--delta", (given["delay_s"],))
    return tuple((name, value) for name, value in given.items() if value is not None)


def cmd_simulate(args: argparse.Namespace) -> None:
    """One closed-loop treadmill run: prints the per-run results, writes JSON (and CSV)."""
    check_outputs(files={"--out": args.out, "--csv": args.csv})
    if args.condition != ASSIST_ON and args.controller is not None:
        print(f"exosim simulate: warning: --controller is ignored by --condition "
              f"{args.condition}", file=sys.stderr)
    controller = args.controller or _SIM.controller
    if args.condition == ASSIST_ON and controller == "gmf":
        if not DEFAULT_WEIGHTS.is_file():
            raise ValueError(f"no trained GMF weights at {DEFAULT_WEIGHTS}; train and export "
                             f"them first, or use --controller oracle")
    config = SimConfig(subject=_subject(args), protocol=args.protocol, speed_m_s=args.speed,
                       seconds=args.seconds, condition=args.condition, controller=controller,
                       controller_params=_simulate_params(args, controller),
                       adaptation=args.adaptation,
                       settle_s=args.settle, seed=args.seed,
                       faults=tuple(Fault.parse(text) for text in args.fault))
    result = simulate(config, progress=True)
    summary = result.summary()
    write_json_atomic(args.out, summary)
    if args.csv is not None:
        write_csv_atomic(args.csv, result.columns(), float_format="%.9g")
    label = args.condition + (f" ({controller})" if args.condition == ASSIST_ON else "")
    shown = ("metabolic_proxy_w_per_kg", "hip_positive_work_j_per_kg_per_stride",
             "total_positive_work_j_per_kg_per_stride", "total_margaria_w_per_kg",
             "peak_assist_stance_nm", "peak_assist_swing_nm",
             "exo_positive_work_j_per_stride", "exo_negative_work_j_per_stride",
             "moment_rmse_nm_per_kg", "tracking_rms_deg", "support_force_rms_bw", "n_strides")
    rows = [(key, "n/a" if summary["metrics"][key] is None else f"{summary['metrics'][key]:.4g}")
            for key in shown]
    print(f"Subject {config.subject.label}, {label}, {args.protocol} at {args.speed:g} m/s: "
          f"{result.status}{' (' + result.error + ')' if result.error else ''}")
    print(tabulate(rows, headers=("result", "value"), tablefmt="github"))
    if summary["faults"]:
        print(tabulate(summary["faults"], headers="keys", tablefmt="github", missingval="n/a"))
    written = f"{args.out}" + (f" and {args.csv}" if args.csv else "")
    print(f"{summary['simulated_s']:.1f} s simulated in {result.wall_s:.1f} s wall "
          f"(after the reference gait); wrote {written}")
    if result.status != "ok":
        raise SystemExit(1)


def cmd_sweep(args: argparse.Namespace) -> None:
    """Subject × speed × condition cells on a local pool or Ray: results, summary, plots."""
    check_outputs(folders={"--out": args.out})
    conditions = _names(args.conditions, "--conditions", CONDITIONS, "not in")
    config = SweepConfig(subjects=resolve_subjects(args.subjects),
                         speeds_m_s=parse_speeds(args.speeds), conditions=conditions,
                         controller=args.controller,
                         seconds=args.seconds)
    record = ((args.record == "all") if args.record in (None, "all")
              else parse_speeds(args.record, "--record"))
    if args.address is not None and args.workers is not None:
        print("exosim sweep: warning: --workers is ignored with --address (the cluster's CPUs "
              "run the tasks)", file=sys.stderr)
    executor = make_executor(args.executor, workers=args.workers, address=args.address)
    print(f"sweep of {len(config.cells)} cells ({len(config.subjects)} person(s) x "
          f"{len(config.speeds_m_s)} speeds x {len(conditions)} conditions, "
          f"{config.seconds:g} s each) on {args.executor} into {args.out}", file=sys.stderr,
          flush=True)
    outcome = run_sweep(config, args.out, executor, record=record)
    sweep_report.write_report(outcome)
    rows = [(sweep_report.COMPARISON_NAMES[pair], f"{change:+.1f} %",
             f"{sweep_report.STUDY_CHANGES_PCT[pair]:+.1f} %")
            for pair, change in sweep_report.sweep_arrays(outcome).overall_changes_pct().items()
            if set(pair) <= set(conditions)]
    statuses = [r.status for r in outcome.results.values()]
    print(tabulate(rows, headers=("metabolic proxy change", "exosim", "study (people)"),
                   tablefmt="github"))
    print(f"{outcome.ran} cell(s) run, {outcome.skipped} already done "
          f"({statuses.count('ok')} ok, {len(statuses) - statuses.count('ok')} not ok) in "
          f"{outcome.wall_s:.1f} s; wrote {args.out / 'results.csv'}, results.parquet, "
          f"{sweep_report.SUMMARY_FILE} and plots")


_SEARCH_GRIDS = {"k_values": "--k", "delta_values_s": "--delta", "kappa_values_nm": "--kappa",
                 "delta_t_values_s": "--delay"}
"""`exosim.runs.search.SearchConfig` grid field -> `exosim search` option."""


def cmd_search(args: argparse.Namespace) -> None:
    """Assistance search: per speed, the (gain, delay) with the largest proxy reduction."""
    check_outputs(folders={"--out": args.out})
    controllers = _names(args.controller, "--controller", tuple(SPACES),
                         "cannot be searched; allowed:")
    given = {field: (option, getattr(args, option[2:])) for field, option in _SEARCH_GRIDS.items()
             if getattr(args, option[2:]) is not None}
    for option, _ in given.values():
        if not any(option in (SPACES[c].gain_option, SPACES[c].delay_option)
                   for c in controllers):
            raise ValueError(f"{option} does not apply to --controller {args.controller}")
    grid = {field: parse_values(text, option) for field, (option, text) in given.items()}
    config = SearchConfig(controllers=controllers, speeds_m_s=parse_speeds(args.speeds),
                          seconds=args.seconds, refine=args.refine, subject=_subject(args),
                          seed=args.seed, **grid)
    executor = make_executor(args.executor, workers=args.workers, address=args.address)
    print(f"assistance search: {', '.join(controllers)} at "
          f"{', '.join(f'{v:g}' for v in config.speeds_m_s)} m/s, {config.seconds:g} s per run, "
          f"{config.refine} refinement round(s), on {args.executor} into {args.out}",
          file=sys.stderr, flush=True)
    outcome = run_search(config, args.out, executor)
    search_report.write_report(outcome)
    rows = []
    for controller in controllers:
        space = SPACES[controller]
        for speed in config.speeds_m_s:
            best, reference = outcome.best(controller, speed), outcome.reference(controller, speed)
            rows.append((controller, f"{speed:.2f}",
                         "–" if best is None else space.describe(best.gain, best.delay_s),
                         "–" if best is None else f"{best.change_pct:+.1f} %",
                         f"{reference.change_pct:+.1f} %"))
    print(tabulate(rows, headers=("controller", "speed, m/s", "best", "proxy change at best",
                                  "at the reference point"), tablefmt="github"))
    print(f"{outcome.ran} run(s), {outcome.skipped} already done, in {outcome.wall_s:.1f} s; "
          f"wrote {args.out / search_report.TABLE_FILE}, {search_report.SUMMARY_FILE} and "
          f"{', '.join(search_report.heatmap_file(v) for v in config.speeds_m_s)}")


def cmd_env_check(args: argparse.Namespace) -> None:
    """Checks the Gymnasium and dm_control envs; a controller as the policy vs `simulate`."""
    config = SimConfig(subject=_subject(args), protocol=args.protocol, speed_m_s=args.speed,
                       seconds=args.seconds, condition=args.condition, controller=args.controller,
                       settle_s=min(SimConfig.settle_s, args.seconds / 3))
    found = check(config, args.id)
    warned = found.checker_warnings
    print(f"check_env({args.id}): " + (f"{len(warned)} warning(s):\n  " + "\n  ".join(warned)
                                       if warned else "passed, no warnings"))
    print(f"rgb_array rendering: {found.rendering}")
    print(f"dm_control: {found.dm_control_steps} steps, every observation within its spec")
    rows = [(key, f"{found.policy.metrics[key]:.6g}", f"{found.simulated.metrics[key]:.6g}")
            for key in _RECORD_METRICS]
    print(tabulate(rows, headers=("metric", f"{args.controller} through the env", "simulate"),
                   tablefmt="github"))
    if found.checker_warnings or found.policy.status != "ok":
        raise SystemExit(1)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exosim", description="MuJoCo testbed for hip-exoskeleton control.")
    parser.add_argument("--version", action="version", version=f"exosim {version('exosim')}")
    commands = parser.add_subparsers(dest="command", required=True)

    model = commands.add_parser("model", help="build a subject's model, print its summary")
    _add_subject_args(model)
    model.add_argument("--no-exo", action="store_true", help="the model without the exo")
    model.add_argument("--out", type=Path, help="write the self-contained MJCF here")
    model.set_defaults(func=cmd_model)

    gait = commands.add_parser(
        "gait", help="reference gait and inverse dynamics along a protocol: CSV, plot, summary",
        description="Synthesises the subject's reference treadmill gait, runs inverse dynamics "
                    "and writes one CSV row per sample (columns: exosim.gait_tables).")
    _add_subject_args(gait)
    gait.add_argument("--speed", type=float,
                      help=f"belt speed, m/s, in [{SPEED_RANGE_M_S[0]}, {SPEED_RANGE_M_S[1]}] "
                           f"(default {_GAIT_DEFAULT_SPEED_M_S}); "
                           f"the held speed of start-stop; ignored by study")
    gait.add_argument("--seconds", type=float,
                      help=f"duration of the constant-speed trial, s (default "
                           f"{_GAIT_DEFAULT_SECONDS:g}); ignored by study (921 s: 28 speeds "
                           f"0.50-1.85 m/s, 30 s each) and start-stop (26 s: stand 5 s, 10 s "
                           f"at --speed, stand 5 s)")
    gait.add_argument("--protocol", choices=PROTOCOLS,
                      default="constant", help="speed protocol (default constant)")
    gait.add_argument("--rate", type=float, default=100.0,
                      help="sampling rate, Hz, in [100, 2000] (default 100)")
    gait.add_argument("--out", type=Path, required=True, help="write the CSV here")
    gait.add_argument("--plot", type=Path,
                      help="write the gait-cycle figure here (.png, .pdf, .svg, ...)")
    gait.set_defaults(func=cmd_gait)

    recorded = commands.add_parser(
        "id", help="inverse dynamics of recorded kinematics (OpenSim .mot/.sto or CSV)",
        description="Reads recorded joint angles (exosim.io.read_kinematics), resamples and "
                    "low-pass filters them, detects stance from the feet's motion and runs "
                    "kinematics-only inverse dynamics on the subject's model "
                    "(exosim.measured, exosim.dynamics); with --grf, the measured ground "
                    "forces are applied at the feet and set the stance instead.")
    recorded.add_argument("--kinematics", type=Path, required=True,
                          help=".mot/.sto (OpenSim coordinates) or .csv (exosim columns)")
    recorded.add_argument("--mass", type=float, required=True, help="body mass, kg")
    recorded.add_argument("--height", type=float, required=True, help="standing height, m")
    recorded.add_argument("--sex", choices=SEXES, default="male")
    recorded.add_argument("--rate", type=float, default=100.0,
                          help="resampling rate, Hz (default 100)")
    recorded.add_argument("--cutoff", type=float, default=6.0,
                          help="zero-lag Butterworth cut-off, Hz (default 6, as OpenSim "
                               "subject01's walk_Setup_ID.xml)")
    recorded.add_argument("--grf", type=Path,
                          help="measured ground forces, OpenSim external-loads .mot/.sto (per "
                               "foot force v{x,y,z} N, point p{x,y,z} m, torque {x,y,z} Nm, "
                               "OpenSim's ground frame): applied in place of the "
                               "kinematics-only estimate, over the window they cover; stance "
                               f"where a foot's vertical force exceeds {GRF_STANCE_N:g} N")
    default_map = ",".join(f"{side}={prefix}" for side, prefix in DEFAULT_GRF_MAP.items())
    recorded.add_argument("--grf-map",
                          help="which column prefix is which foot: l=PREFIX,r=PREFIX, the "
                               "prefix of the force and point columns (PREFIXvx, PREFIXpx); "
                               "torque columns: the prefix with 'force' made 'torque' "
                               f"(default {default_map}, OpenSim's)")
    recorded.add_argument("--out", type=Path, help="write the gait columns here (CSV)")
    recorded.set_defaults(func=cmd_id)

    dataset = commands.add_parser(
        "dataset", help="simulate the GMF estimation dataset (study cohort and protocol)",
        description="Simulated people (the study's cohort) walk the study protocol; encoder hip "
                    "kinematics and inverse-dynamics hip moments are stored per subject "
                    "(training.data), regenerated only when the config changes, resumable; "
                    "plus the t-SNE subject split (training.splits).")
    dataset.add_argument("--out", type=Path, required=True, help="dataset folder")
    dataset.add_argument("--subjects", type=int, default=20, help="number of people (>= 2)")
    dataset.add_argument("--protocol", choices=FIXED_PROTOCOLS, default=FIXED_PROTOCOLS[0],
                         help="study: 28 speeds x 30 s; short: 3 speeds x 10 s (quick runs)")
    dataset.add_argument("--seed", type=int, default=0, help="seed of cohort, styles and split")
    dataset.add_argument("--workers", type=int, help="processes (default: one per core)")
    dataset.set_defaults(func=cmd_dataset)

    train = commands.add_parser(
        "train", help="run the study's experiments (accuracy, generalization) or train the "
                      "shipped weights (ship)",
        description="Trains every model of the experiment on the study's t-SNE split, resumes "
                    "finished runs, writes results.json, report.md and plots "
                    "(training.experiments, training.report).")
    train.add_argument("--experiment", choices=("accuracy", "generalization", "ship"),
                       required=True)
    train.add_argument("--repeats", type=int,
                       help="repetitions with seeds seed, seed + 1, ... (default 5; 2 with "
                            "--quick; 1 for ship)")
    train.add_argument("--quick", action="store_true",
                       help="8 people, 3 speeds x 10 s, 5 epochs of 2048 windows: checks "
                            "the pipeline in under 3 minutes")
    train.add_argument("--methods", nargs="+", choices=("b1", "b2", "gmf", "gmf_invertible"),
                       help="methods to train (default: accuracy all four; generalization "
                            "b1 b2 gmf)")
    train.add_argument("--data", type=Path,
                       help="dataset folder (loaded as it is, or generated there); default: "
                            "generated once in $EXOSIM_CACHE or ~/.cache/exosim")
    train.add_argument("--seed", type=int, default=0, help="seed of the split and repeat 0")
    train.add_argument("--folds", type=int, default=0,
                       help="0: the study's t-SNE split (default); K >= 2: leave-subjects-out "
                            "K-fold, testing on fold --fold")
    train.add_argument("--fold", type=int, default=0, help="the held-out fold, 0 .. K-1")
    train.add_argument("--device", choices=("cpu", "cuda", "auto"), default="auto")
    train.add_argument("--out", type=Path, required=True, help="experiment folder")
    train.set_defaults(func=cmd_train)

    estimate = commands.add_parser(
        "estimate", help="estimate hip moments from recorded kinematics with trained weights",
        description="Resamples recorded hip angles (OpenSim .mot/.sto or CSV with time_s, "
                    "hip_flexion_l_rad, hip_flexion_r_rad) to the weights' rate, "
                    "differentiates them as the training inputs and runs estimator and decoder "
                    "(training.estimate); writes time_s and hip_flexion_moment_{l,r}_nm_per_kg_"
                    "est; with true moment columns in the input, RMSE and correlation too.")
    estimate.add_argument("--kinematics", type=Path, required=True,
                          help=".mot/.sto (OpenSim coordinates) or .csv (exosim columns)")
    estimate.add_argument("--mass", type=float, required=True, help="body mass, kg")
    estimate.add_argument("--height", type=float, required=True, help="standing height, m")
    estimate.add_argument("--weights", type=Path,
                          help="weights file (default: the shipped "
                               "assets/weights/gmf_gru.safetensors)")
    estimate.add_argument("--out", type=Path, required=True,
                          help="CSV to write; metrics go to the same name with .json")
    estimate.set_defaults(func=cmd_estimate)

    rec = commands.add_parser(
        "record", help="simulate one run and write a Rerun recording (.rrd)",
        description="Runs the closed-loop simulation (exosim.sim) and records it for the Rerun "
                    "viewer (exosim.recording): the humanoid and exo in 3-D, ground forces, "
                    "encoder angles, estimated and true hip moments, assistance torque, hip "
                    "power, gait phase and belt speed on the sim_time timeline.")
    _add_subject_args(rec)
    _add_run_args(rec)
    rec.add_argument("--out", type=Path, required=True,
                     help="the .rrd file to write (missing folders are created)")
    rec.set_defaults(func=cmd_record)

    sim = commands.add_parser(
        "simulate", help="closed-loop treadmill run: the person, the exo, a controller",
        description="Simulates the subject walking the reference gait on the treadmill in one "
                    "condition (exosim.sim): prints the per-run results, writes them as JSON "
                    "(config, status, metrics with units in the names) and optionally the time "
                    "series as CSV. --seed picks the gait style and seeds the run.")
    _add_subject_args(sim)
    _add_run_args(sim)
    sim.add_argument("--k", type=float,
                     help=f"gmf/oracle assistance ratio (default {_MID_LEVEL.gain_k:g})")
    sim.add_argument("--delta", type=float,
                     help=f"gmf/oracle/dof delay, s (default {_MID_LEVEL.delay_s:g} for "
                          f"gmf/oracle; dof's own default)")
    sim.add_argument("--kappa", type=float, help="dof feedback gain, Nm (default: dof's own)")
    sim.add_argument("--adaptation", type=float, default=_SIM.adaptation,
                     help="share of the exo torque the person takes off their hip, 0-1 "
                          f"(default {_SIM.adaptation:g})")
    sim.add_argument("--settle", type=float, default=_SIM.settle_s,
                     help=f"initial seconds left out of the metrics (default {_SIM.settle_s:g})")
    sim.add_argument("--out", type=Path, required=True, help="write the JSON results here")
    sim.add_argument("--csv", type=Path, help="write the time series here")
    sim.add_argument("--fault", action="append", default=[],
                     metavar="KIND[:START:DURATION[:VALUE]]",
                     help=f"inject a fault (repeatable; {', '.join(FAULT_KINDS)}; start and "
                          "duration in s, value per kind: exosim.sim.faults)")
    sim.set_defaults(func=cmd_simulate)

    sweep = commands.add_parser(
        "sweep", help="speed sweep: every subject x speed x condition, local pool or Ray",
        description="Runs every subject x speed x condition cell (exosim.runs.sweep) on a local "
                    "process pool (one per core) or as Ray tasks, resumably: DIR/results.csv "
                    "and .parquet (one row per cell), DIR/summary.md (the metabolic proxy's "
                    "changes beside the study's) and plots (exosim.runs.sweep_report).")
    subject = DEFAULT_SUBJECT
    sweep.add_argument("--subjects", default="default",
                       help=f"default ({subject.height_m:g} m, {subject.mass_kg:g} kg, "
                            f"{subject.sex}), study (the study's 20 people) or a CSV with "
                            f"columns height_m, mass_kg and optional name, sex, seed")
    sweep.add_argument("--speeds", default=DEFAULT_SPEEDS,
                       help=f"start:stop:step and/or comma-separated speeds, m/s, in "
                            f"[{SPEED_RANGE_M_S[0]}, {SPEED_RANGE_M_S[1]}] (default "
                            f"{DEFAULT_SPEEDS}, the study's 28)")
    sweep.add_argument("--conditions", default=",".join(CONDITIONS),
                       help=f"comma-separated subset of {', '.join(CONDITIONS)} (default all)")
    sweep.add_argument("--controller", default=SweepConfig.controller,
                       help=f"assist-on controller: {SweepConfig.controller} (default, shipped "
                            f"weights), oracle, dof, phase, or any registered name")
    sweep.add_argument("--seconds", type=float, default=_SWEEP_SECONDS,
                       help=f"duration of each cell, s, > {_SIM.settle_s:g} (default "
                            f"{_SWEEP_SECONDS:g})")
    sweep.add_argument("--executor", choices=EXECUTORS, default=EXECUTORS[0],
                       help="local process pool (default) or Ray tasks (pip install "
                            "'exosim[ray]')")
    sweep.add_argument("--address",
                       help="with --executor ray: a running cluster, auto or HOST:PORT "
                            "(default: start a local Ray instance of --workers CPUs)")
    sweep.add_argument("--workers", type=int,
                       help="processes or local Ray CPUs (default: one per core)")
    sweep.add_argument("--record", nargs="?", const="all", metavar="SPEEDS",
                       help="also write Rerun recordings to DIR/recordings/: of every cell, or "
                            "of the cells at SPEEDS (as --speeds, e.g. 1.25)")
    sweep.add_argument("--out", type=Path, required=True,
                       help="sweep folder (DIR); a restarted sweep resumes there")
    sweep.set_defaults(func=cmd_sweep)

    mid, dof = SPACES["oracle"], SPACES["dof"]
    search = commands.add_parser(
        "search", help="assistance search: the (k, delta) or (kappa, delta_t) that saves most",
        description="Searches, per speed, a grid of (k, delta) for gmf and oracle or (kappa, "
                    "delta_t) for dof for the largest reduction of the person's metabolic proxy "
                    "vs assist-off at the same speed (exosim.runs.search), reported as the change "
                    "(assisted - assist-off) / assist-off, negative for a saving, as in sweep; "
                    "resumably: "
                    f"DIR/{search_report.TABLE_FILE} (every run), DIR/"
                    f"{search_report.SUMMARY_FILE} (the best point beside the study's "
                    f"{mid.describe(*mid.reference)}) and DIR/heatmap_<speed>.png. Grids are "
                    "start:stop:step and/or comma-separated values.")
    _add_subject_args(search)
    search.add_argument("--controller", default=",".join(_SEARCH.controllers),
                        help=f"comma-separated {', '.join(SPACES)} (default "
                             f"{','.join(_SEARCH.controllers)})")
    search.add_argument("--speeds", default=",".join(f"{v:g}" for v in _SEARCH.speeds_m_s),
                        help=f"start:stop:step and/or comma-separated speeds, m/s, in "
                             f"[{SPEED_RANGE_M_S[0]}, {SPEED_RANGE_M_S[1]}] (default "
                             f"{','.join(f'{v:g}' for v in _SEARCH.speeds_m_s)})")
    search.add_argument("--k", help=f"gmf/oracle assistance ratios (default {mid.default_gains})")
    search.add_argument("--delta", help=f"gmf/oracle delays, s (default {mid.default_delays})")
    search.add_argument("--kappa", help=f"dof feedback gains, Nm (default {dof.default_gains})")
    search.add_argument("--delay", help=f"dof delays delta_t, s (default {dof.default_delays})")
    search.add_argument("--refine", type=int, default=_SEARCH.refine,
                        help="rounds of a finer 3 x 3 grid around the best point (default "
                             f"{_SEARCH.refine})")
    search.add_argument("--seconds", type=float, default=_SEARCH.seconds,
                        help=f"duration of each run, s, > {_SIM.settle_s:g} (default "
                             f"{_SEARCH.seconds:g})")
    search.add_argument("--executor", choices=EXECUTORS, default=EXECUTORS[0],
                        help="local process pool (default) or Ray tasks")
    search.add_argument("--address", help="with --executor ray: auto or HOST:PORT of a cluster")
    search.add_argument("--workers", type=int,
                        help="processes or local Ray CPUs (default: one per core)")
    search.add_argument("--out", type=Path, required=True,
                        help="search folder (DIR); a restarted search resumes there")
    search.set_defaults(func=cmd_search)

    env_check = commands.add_parser(
        "env-check", help="check the Gymnasium and dm_control envs, run a controller as policy",
        description="Runs gymnasium's check_env on the env, one dm_control episode against its "
                    "specs, and a registered controller as the env's policy beside `exosim "
                    "simulate` of the same run (exosim.envs).")
    _add_subject_args(env_check)
    env_check.add_argument("--id", default="exosim/HipExo-v0",
                           choices=("exosim/HipExo-v0", "exosim/HipExoRandom-v0",
                                    "exosim/HipExoStartStop-v0"), help="env id to check")
    env_check.add_argument("--controller", default="oracle", help="registered controller")
    env_check.add_argument("--condition", default=ASSIST_ON, choices=CONDITIONS)
    env_check.add_argument("--protocol", choices=PROTOCOLS, default="constant")
    env_check.add_argument("--speed", type=float, default=1.25, help="belt speed, m/s")
    env_check.add_argument("--seconds", type=float, default=5.0, help="episode length, s")
    env_check.set_defaults(func=cmd_env_check)

    validate = commands.add_parser(
        "validate", help="compare the simulated person with the published references")
    checks = validate.add_subparsers(dest="check", required=True)
    gait_check = checks.add_parser(
        "gait", help="kinetics per speed against Winter, Schwartz 2008 and OpenSim subject01",
        description="Runs each person's reference gait and inverse dynamics at each speed and "
                    "compares the left leg's mean moments, powers and ground forces with every "
                    "reference (exosim.validation): prints the headline table, writes "
                    "DIR/summary.md, matches.csv, speeds.csv and one figure per speed.")
    default_speeds = ",".join(f"{v:g}" for v in validation.VALIDATION_SPEEDS_M_S)
    gait_check.add_argument("--speeds", default=default_speeds,
                            help=f"speeds, m/s, as for sweep (default {default_speeds})")
    gait_check.add_argument("--subjects", default="default",
                            help="default, study (the study's 20 people), extremes (1.50 m / "
                                 "50 kg and 1.95 m / 95 kg) or a subjects CSV as for sweep")
    gait_check.add_argument("--seconds", type=float, default=6.0,
                            help="trial length per speed, s (default 6)")
    gait_check.add_argument("--rate", type=float, default=200.0,
                            help="sampling rate, Hz (default 200)")
    gait_check.add_argument("--out", type=Path, default=Path("validation"),
                            help="output folder (default validation)")
    gait_check.set_defaults(func=cmd_validate)

    bench = commands.add_parser("bench", help="run the benchmarks, write bench.json")
    bench.add_argument("--quick", action="store_true", help="short runs (under a minute)")
    bench.add_argument("--only", nargs="+", metavar="SUITE", help="run only these suites")
    bench.add_argument("--out", type=Path, default=Path("bench.json"))
    bench.set_defaults(func=cmd_bench)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread as Python raises KeyboardInterrupt for SIGINT."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


def main(argv: list[str] | None = None) -> None:
    """Runs one command. Bad input exits with code 2 and one line; SIGINT and SIGTERM end any
    command with one line and exit code 130 / 143 (128 + the signal), keeping every result
    already written (sweeps, searches, datasets and training resume from them)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    command: Callable[[argparse.Namespace], None] = args.func
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main_thread else None
    try:
        command(args)
    except (ValueError, OSError) as error:  # OSError: missing or unreadable files
        parser.exit(2, f"exosim {args.command}: error: {error}\n")
    except KeyboardInterrupt as stop:
        number = signal.SIGTERM if isinstance(stop, Terminated) else signal.SIGINT
        parser.exit(128 + number, f"exosim {args.command}: stopped by {number.name}; results "
                                  f"already written are kept (a restarted sweep, search, "
                                  f"dataset or train resumes from them)\n")
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)
