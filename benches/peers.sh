#!/usr/bin/env bash
# Peers side by side with hdma in one run: the `edt` package (edt.edtsq, single thread) and
# scipy.ndimage.distance_transform_edt against `hdma bench` (gpu and cpu), with an exactness
# cross-check of the DT² against `hdma edt` and the memory-bandwidth floor of the EDT.
#
#   benches/peers.sh [--runs N] [--large-runs M] [--large-warmup W] [--large-stage-runs S] [VOL ...]
#
# Without volumes: bunny-64/128/256/512 from ../shared/data/volgallery. Volumes of 512³ voxels
# or more get --large-runs runs (default 1). Creates a virtualenv under target/peers-venv
# (python3 -m venv) and pip-installs edt, scipy and numpy into it on first use. Prints Markdown
# tables on stdout, progress on stderr, and writes target/peers/results.json.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
venv="$root/target/peers-venv"
if [ ! -x "$venv/bin/python" ]; then
    echo "peers: creating $venv" >&2
    python3 -m venv "$venv"
fi
if ! "$venv/bin/python" -c "import edt, scipy, numpy" 2>/dev/null; then
    "$venv/bin/pip" install --quiet --disable-pip-version-check edt scipy numpy
fi
echo "peers: cargo build --release" >&2
cargo build --release --quiet
opts=()
vols=()
while [ $# -gt 0 ]; do
    case "$1" in
        --runs|--large-runs|--large-voxels|--large-warmup|--large-stage-runs|--threshold|--out) opts+=("$1" "$2"); shift 2 ;;
        --skip-hdma-bench) opts+=("$1"); shift ;;
        *) vols+=("$1"); shift ;;
    esac
done
if [ ${#vols[@]} -eq 0 ]; then
    data="$root/../shared/data/volgallery"
    vols=("$data/bunny-64.vol" "$data/bunny-128.vol" "$data/bunny-256.vol" "$data/bunny-512.vol")
fi
# peers.py unsets OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE for the scipy command only.
exec "$venv/bin/python" "$root/benches/peers.py" --hdma "$root/target/release/hdma" \
    --out "$root/target/peers/results.json" "${opts[@]}" "${vols[@]}"
