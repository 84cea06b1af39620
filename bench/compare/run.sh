#!/usr/bin/env bash
# The side-by-side comparison of wristemg with NumPy/SciPy/scikit-learn (and LibEMG's
# features, when it installs), on the public recordings in ../shared/data.
#
#   bench/compare/run.sh [--quick] [--no-libemg] [other compare.py options]
#
# Makes two virtual environments under target/ (the pinned scientific stack; LibEMG in its
# own, since it pins an older NumPy), builds target/release/wristemg if it is missing, checks
# the Python chain against ../shared/golden, then runs every study on both sides back to back
# and prints wall times, ratios and metric differences. Exit status 1 on any FAIL line.
# --quick: 3 subjects of the Myo data set instead of 22. Takes minutes; not part of CI.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
cd "$root"
python="${PYTHON:-python3.11}"
command -v "$python" >/dev/null || python=python3
venv="$root/target/compare-venv"
libemg_venv="$root/target/compare-venv-libemg"
want_libemg=1
args=()
for a in "$@"; do
  case "$a" in
    --no-libemg) want_libemg=0 ;;
    *) args+=("$a") ;;
  esac
done

if [ ! -x "$venv/bin/python" ]; then
  echo "run.sh: creating $venv"
  "$python" -m venv "$venv"
fi
"$venv/bin/pip" install -q --disable-pip-version-check -r "$here/requirements.txt"

libemg_args=()
if [ "$want_libemg" = 1 ]; then
  if [ ! -x "$libemg_venv/bin/python" ]; then
    "$python" -m venv "$libemg_venv"
  fi
  if "$libemg_venv/bin/pip" install -q --disable-pip-version-check libemg==2.0.3 \
      > "$root/target/compare-libemg-install.log" 2>&1 \
      && "$libemg_venv/bin/python" -c "import libemg.feature_extractor" >>"$root/target/compare-libemg-install.log" 2>&1; then
    libemg_args=(--libemg-python "$libemg_venv/bin/python")
  else
    echo "run.sh: LibEMG did not install or import (log: target/compare-libemg-install.log); its feature comparison is skipped"
  fi
fi

if [ ! -x "$root/target/release/wristemg" ]; then
  echo "run.sh: building target/release/wristemg"
  CARGO_INCREMENTAL=0 cargo build --release -p wristemg
fi

cd "$here"
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
"$venv/bin/python" golden.py
exec "$venv/bin/python" compare.py "${libemg_args[@]}" "${args[@]}"
