# Sourced by scripts/main.sh and scripts/test.sh: creates .venv in the checkout and installs the
# pinned project into it. Reinstalls only when pyproject.toml changed (a hash stamp in .venv).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$repo/.venv"
stamp="$venv/.exosim-installed"
want="$(sha256sum "$repo/pyproject.toml" | cut -d' ' -f1)"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    echo "exosim: installing pinned dependencies into $venv (first run takes about a minute)" >&2
    # torch first: this exact pin takes the CPU build; anything looser pulls a CUDA build.
    "$venv/bin/pip" install --quiet --disable-pip-version-check "torch==2.13.0"
    "$venv/bin/pip" install --quiet --disable-pip-version-check -e "$repo[dev]"
    echo "$want" > "$stamp"
fi
export PATH="$venv/bin:$PATH"
export MUJOCO_GL="${MUJOCO_GL:-disable}"
cd "$repo"
