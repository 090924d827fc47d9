#!/usr/bin/env bash
# The main job on a fresh machine: bootstraps .venv, then runs exosim's main command.
source "$(dirname "${BASH_SOURCE[0]}")/bootstrap.sh"
exosim model --height 1.70 --mass 67 --sex male "$@"
