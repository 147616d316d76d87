#!/usr/bin/env bash
# Whole-robot benchmark: `hdma robot` on PyBullet's Panda (franka_panda/panda.urdf, from the
# pybullet_data package) at default settings, RUNS timed runs after a warm-up; prints the
# median, min and max wall seconds and the sphere count.
# usage: benches/panda.sh [RUNS] [more `hdma robot` options, e.g. --backend cpu]
# PYTHON (default target/ci-venv/bin/python, the venv .ci/run builds) must import pybullet_data.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-5}
shift || true
py=${PYTHON:-target/ci-venv/bin/python}
urdf=$("$py" -c 'import os, pybullet_data; print(os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf"))')
cargo build --release -q
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
target/release/hdma robot "$urdf" --out-dir "$out/warm" "$@" | tail -1
for _ in $(seq "$runs"); do
  s=$(date +%s%N)
  target/release/hdma robot "$urdf" --out-dir "$out/run" --force "$@" >/dev/null
  e=$(date +%s%N)
  echo $(( (e - s) / 1000000 ))
done | sort -n | awk '{ a[NR] = $1 / 1000 } END { printf "panda: median %.2f s over %d runs (min %.2f, max %.2f)\n", a[int((NR + 1) / 2)], NR, a[1], a[NR] }'
