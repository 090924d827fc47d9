"""The `exosim` command. Each subcommand is a small function that wires the core together."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from tabulate import tabulate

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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exosim", description="MuJoCo testbed for hip-exoskeleton control.")
    commands = parser.add_subparsers(dest="command", required=True)

    model = commands.add_parser("model", help="build a subject's model, print its summary")
    _add_subject_args(model)
    model.add_argument("--no-exo", action="store_true", help="the model without the exo")
    model.add_argument("--out", type=Path, help="write the self-contained MJCF here")
    model.set_defaults(func=cmd_model)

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
    except (ValueError, FileNotFoundError) as error:
        parser.exit(2, f"exosim {args.command}: error: {error}\n")
