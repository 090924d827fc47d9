#!/usr/bin/env bash
# The test command on a fresh machine: bootstraps .venv, lints, runs the test suite.
# pytest exits non-zero when a test fails and with 5 when no test ran; both fail this script.
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
ruff check .
EXOSIM_FULL_TESTS=1 python -m pytest "$@"  # the slow tests and full hypothesis counts too
