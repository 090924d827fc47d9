#!/usr/bin/env bash
# The main job on a fresh machine: bootstraps .venv, then runs the default speed sweep — the default
# subject at the study's 28 speeds in no-exo / assist-off / assist-on with the shipped GMF weights —
# writing out/sweep/{results.csv,summary.md,*.png} and Rerun recordings of the 1.25 m/s cells.
# Restarted, it resumes; extra arguments go to `exosim sweep`.
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
exosim sweep --out out/sweep --record 1.25 "$@"
