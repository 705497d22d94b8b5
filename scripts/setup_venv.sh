#!/usr/bin/env bash
# Create or update the project's venv, .venv: the pins of requirements.txt,
# then this package itself with a plain `pip install .` (see setup.py for how
# that also gives `ros2 run` its <venv>/lib/impedance_learning/<exe>).
# Safe to run again and again: requirements are reinstalled only when
# requirements.txt changed (a hash stamp in the venv); the package always is,
# so code changes land.
set -euo pipefail

repo=$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd -P)
cd "$repo"
venv="$repo/.venv"
python="$venv/bin/python"
pip=("$python" -m pip --disable-pip-version-check --quiet)

# One set-up at a time (two test runs started together would race in pip).
if command -v flock >/dev/null; then
  exec 9<"$repo"
  flock 9
fi

if ! "$python" -c '' 2>/dev/null; then
  base=
  for candidate in python3.11 python3; do
    # A pyenv shim exists even for a version that is not installed: try it.
    if "$candidate" -c 'import sys; assert sys.version_info >= (3, 11)' 2>/dev/null; then
      base=$candidate
      break
    fi
  done
  if [[ -z $base ]]; then
    echo "setup_venv: needs python3.11 (or a python3 >= 3.11) on PATH" >&2
    exit 1
  fi
  echo "setup_venv: creating $venv with $(command -v "$base")" >&2
  "$base" -m venv --clear "$venv"
fi

stamp="$venv/.requirements.sha256"
wanted=$(sha256sum requirements.txt | cut -d' ' -f1)
if [[ ! -f $stamp || $(<"$stamp") != "$wanted" ]]; then
  echo "setup_venv: installing requirements.txt into $venv" >&2
  "${pip[@]}" install -r requirements.txt
  printf '%s\n' "$wanted" >"$stamp"
fi

# setuptools reuses build/ between builds and never drops a module deleted
# from the source, so build the wheel from a clean slate (build/<package> of a
# colcon workspace rooted here is left alone).
rm -rf build/lib build/bdist.* build/temp.*
"${pip[@]}" install .

# Compile the per-step kernels (numba, core/kernels.py) into the installed
# package's cache now, rather than in the first nodes of a run, all at once.
(cd / && "$python" -c 'import impedance_learning.core.kernels')
