"""The `exosim` command. Each subcommand is a small function that wires the core together."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from tabulate import tabulate

from exosim.protocols import PROTOCOLS, SPEED_RANGE_M_S, SpeedProfile, make_protocol, start_stop
from exosim.subject import SEXES, Subject


def _add_subject_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--height", type=float, default=1.70, help="standing height, m")
    parser.add_argument("--mass", type=float, default=67.0, help="body mass, kg")
    parser.add_argument("--sex", choices=SEXES, default="male")
    parser.add_argument("--seed", type=int, default=0, help="seed of the gait style")


def _subject(args: argparse.Namespace) -> Subject:
    return Subject(height_m=args.height, mass_kg=args.mass, sex=args.sex, seed=args.seed)


def cmd_model(args: argparse.Namespace) -> None:
    """Prints the subject model's summary; optionally writes its self-contained MJCF."""
    from exosim.exo import ExoSpec
    from exosim.io import write_text_atomic
    from exosim.model import build, standing_summary

    subject = _subject(args)
    built = build(subject, exo=None if args.no_exo else ExoSpec())
    summary = standing_summary(built)
    rows = [(name, f"{mass:.3f}", f"{length:.3f}")
            for name, (mass, length) in summary.segments.items()]
    print(f"Subject {subject.label}: {subject.height_m:.3f} m, {subject.mass_kg:.1f} kg, "
          f"{subject.sex}, BMI {subject.bmi:.1f} kg/m²")
    print(tabulate(rows, headers=("segment", "mass_kg", "length_m"), tablefmt="github"))
    totals = [
        ("person mass (pelvis subtree), kg", f"{summary.person_mass_kg:.3f}"),
        ("standing height, m", f"{summary.standing_height_m:.3f}"),
        ("CoM height, m", f"{summary.com_height_m:.3f} "
                          f"({summary.com_height_m / summary.standing_height_m:.3f} of height)"),
        ("exo mass, kg", f"{summary.exo_mass_kg:.2f}"),
        ("exo peak torque, Nm", f"±{summary.exo_peak_torque_nm:.1f}"),
        ("bodies / dofs / actuators", f"{built.model.nbody} / {built.model.nv} / "
                                      f"{built.model.nu}"),
    ]
    print(tabulate(totals, tablefmt="plain"))
    if args.out:
        write_text_atomic(args.out, built.to_xml())
        print(f"wrote {args.out}")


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
    for path in (args.out, args.plot):
        if path is not None and path.is_dir():
            raise ValueError(f"{path} is a folder; give a file name")
    if args.plot is not None and args.plot.resolve() == args.out.resolve():
        raise ValueError(f"--plot and --out are both {args.out}; give two files")
    ignored = {"study": ("--speed", "--seconds"), "start-stop": ("--seconds",)}
    for option in ignored.get(args.protocol, ()):
        if getattr(args, option[2:]) is not None:
            print(f"exosim gait: warning: {option} is ignored by --protocol {args.protocol}",
                  file=sys.stderr)
    if args.protocol == "study":
        return make_protocol("study")
    if args.protocol == "start-stop":
        return start_stop(speed)
    return make_protocol("constant", speed_m_s=speed, duration_s=seconds)


def cmd_gait(args: argparse.Namespace) -> None:
    """Reference gait along a protocol, its inverse dynamics: CSV, optional plot, summary."""
    protocol = _gait_protocol(args)
    subject = _subject(args)
    # Imported after the checks, so that bad input fails at once.
    from exosim.dynamics import inverse_dynamics
    from exosim.gait import reference_gait
    from exosim.io import write_csv_atomic
    from exosim.model import build
    from exosim.plots import gait_cycle_figure
    from exosim.tables import PROXY_JOINTS, gait_columns, gait_summary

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
        ("residual force RMS, BW", f"{summary['residual_force_rms_bw']:.2e}"),
        ("residual moment RMS, Nm/kg", f"{summary['residual_moment_rms_nm_per_kg']:.4f}"),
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
    if args.out is not None and args.out.is_dir():
        raise ValueError(f"--out {args.out} is a folder; give a file name")
    subject = Subject(height_m=args.height, mass_kg=args.mass, sex=args.sex,
                      name=args.kinematics.stem)
    import numpy as np

    from exosim.dynamics import inverse_dynamics
    from exosim.io import read_kinematics, write_csv_atomic
    from exosim.model import SIDES, build
    from exosim.recorded import trajectory_from_kinematics
    from exosim.tables import gait_columns, gait_summary

    trajectory = trajectory_from_kinematics(read_kinematics(args.kinematics), subject,
                                            rate_hz=args.rate, cutoff_hz=args.cutoff)
    result = inverse_dynamics(build(subject, exo=None, scene="none"), trajectory)
    columns = gait_columns(trajectory, result)
    summary = gait_summary(trajectory, result)
    info = trajectory.info
    rows = [("duration, s", f"{trajectory.time_s[-1] - trajectory.time_s[0]:.3f} "
                            f"({len(trajectory)} samples at {args.rate:g} Hz, "
                            f"low-pass {args.cutoff:g} Hz)"),
            ("belt speed (stance feet), m/s", f"{info['belt_speed_m_s']:.3f}"),
            ("coordinates not in the file (set to 0)", ", ".join(info["missing"]) or "none")]
    for k, side in enumerate(SIDES):
        strides = ~np.isnan(trajectory.phase[:, k])  # samples of complete strides
        if not strides.any():
            rows.append((f"{side}: complete strides", "0"))
            continue
        hip = columns[f"hip_flexion_moment_{side}_nm_per_kg"][strides]
        grf = columns[f"grf_vertical_{side}_bw"][strides]
        rows += [(f"{side}: complete strides (stance fraction)",
                  f"{info['strides'][side]} ({info['stance_fraction'][side]:.2f})"),
                 (f"{side}: hip moment peaks extension / flexion, Nm/kg",
                  f"{hip.min():+.3f} / {hip.max():+.3f}"),
                 (f"{side}: vertical GRF peak, BW", f"{grf.max():.3f}")]
    rows += [("residual force RMS, BW", f"{summary['residual_force_rms_bw']:.2e}"),
             ("residual moment RMS, Nm/kg", f"{summary['residual_moment_rms_nm_per_kg']:.4f}")]
    print(f"Recorded kinematics {args.kinematics} on subject {subject.label}")
    print(tabulate(rows, headers=("quantity (peaks over complete strides)", "value"),
                   tablefmt="github"))
    if args.out:
        write_csv_atomic(args.out, columns, float_format="%.9g")
        print(f"wrote {args.out} ({len(trajectory)} rows, {len(columns)} columns)")


def cmd_bench(args: argparse.Namespace) -> None:
    """Runs the benchmark suites, prints a table and writes bench.json."""
    from bench import SUITES
    from exosim.io import write_json_atomic

    unknown = sorted(set(args.only or ()) - set(SUITES))
    if unknown:
        raise ValueError(f"--only {', '.join(unknown)}: unknown suite; known: {sorted(SUITES)}")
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
    from training.data import DatasetConfig, generate
    from training.splits import embedding_figure, study_split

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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exosim", description="MuJoCo testbed for hip-exoskeleton control.")
    commands = parser.add_subparsers(dest="command", required=True)

    model = commands.add_parser("model", help="build a subject's model, print its summary")
    _add_subject_args(model)
    model.add_argument("--no-exo", action="store_true", help="the model without the exo")
    model.add_argument("--out", type=Path, help="write the self-contained MJCF here")
    model.set_defaults(func=cmd_model)

    gait = commands.add_parser(
        "gait", help="reference gait and inverse dynamics along a protocol: CSV, plot, summary",
        description="Synthesises the subject's reference treadmill gait, runs inverse dynamics "
                    "and writes one CSV row per sample (columns: exosim.tables).")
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
    gait.add_argument("--plot", type=Path, help="write the gait-cycle figure here (PNG)")
    gait.set_defaults(func=cmd_gait)

    recorded = commands.add_parser(
        "id", help="inverse dynamics of recorded kinematics (OpenSim .mot/.sto or CSV)",
        description="Reads recorded joint angles (exosim.io.read_kinematics), resamples and "
                    "low-pass filters them, detects stance from the feet's motion and runs "
                    "kinematics-only inverse dynamics on the subject's model "
                    "(exosim.recorded, exosim.dynamics).")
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
    dataset.add_argument("--protocol", choices=("study", "short"), default="study",
                         help="study: 28 speeds x 30 s; short: 3 speeds x 10 s (quick runs)")
    dataset.add_argument("--seed", type=int, default=0, help="seed of cohort, styles and split")
    dataset.add_argument("--workers", type=int, help="processes (default: one per core)")
    dataset.set_defaults(func=cmd_dataset)

    bench = commands.add_parser("bench", help="run the benchmarks, write bench.json")
    bench.add_argument("--quick", action="store_true", help="short runs (under a minute)")
    bench.add_argument("--only", nargs="+", metavar="SUITE", help="run only these suites")
    bench.add_argument("--out", type=Path, default=Path("bench.json"))
    bench.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    command: Callable[[argparse.Namespace], None] = args.func
    try:
        command(args)
    except (ValueError, OSError) as error:  # OSError: missing or unreadable files
        parser.exit(2, f"exosim {args.command}: error: {error}\n")
