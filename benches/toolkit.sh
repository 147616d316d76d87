#!/usr/bin/env bash
# The peer: the spheretree toolkit's makeTreeMedial (Bradshaw & O'Sullivan, github.com/mlund/
# spheretree, the CMake port), built from source here, on voxel objects; every level's lattice
# excess counted by benches/sphere_excess.py, the same counter that reads hdma tree JSON.
#
#   TOOLKIT_SRC=DIR benches/toolkit.sh [--depth D] [--jobs N] [--skip-run] [--jitter J]
#                                      [--check-intersections] [VOL ...]
#   benches/toolkit.sh --src DIR [same options] [VOL ...]
#
# DIR: the toolkit's source tree, or a (bare) git repository of it, whose HEAD is then exported
# with `git archive` into $TOOLKIT_BUILD/src. Built with cmake (Release) in $TOOLKIT_BUILD
# (default /tmp/spheretree-build: the toolkit's code and objects stay out of this repository).
# Needs cmake and g++ (apt-get install -y cmake g++). Creates target/toolkit-venv (python3 -m
# venv) and pip-installs numpy and scikit-image into it on first use.
#
# Without volumes: ../shared/data/dgtal/Al.100.vol, ../shared/data/dgtal/bunny-128.vol and
# ../shared/data/volgallery/dragon-128.vol, one after another. Object = voxel value > 0.
# Mesh: marching cubes (scikit-image, Lewiner) of the binary object padded by one background
# voxel, iso-level 0.5, vertices in voxel-index space (x, y, z) (voxel (x,y,z) centred at
# (x,y,z)), vertices jittered by <= 0.001 voxel (seeded) because makeTreeMedial segfaults in its
# Voronoi code on the exact, degenerate marching-cubes vertices. Flags: the toolkit's own
# EXAMPLES.txt line for makeTreeMedial with -depth 3 (levels of <= 8, 64, 512 spheres):
#   -branch 8 -depth 3 -testerLevels 2 -numCover 10000 -minCover 5 -initSpheres 1000
#   -minSpheres 200 -erFact 2 -nopause -expand -merge
# (see benches/toolkit.py). Everything runs under `nice -n 10`. SLOW: Al.100 (43k triangles,
# 329k cover points: -minCover 5 per triangle dominates -numCover) took 2118 s of CPU; bunny-128
# (110k triangles) and dragon-128 (80k) take several times that. The tree is built top-down and
# its first levels do not depend on -depth, so --depth 2 (8 and 64 spheres) is much cheaper.
#
# Writes target/toolkit/NAME.obj (--depth D other than 3: target/toolkit/depthD/), NAME-medial.sph, NAME.log and results.json (per object and
# level: spheres, excess %, missed object voxels, run time); prints a Markdown table on stdout,
# progress on stderr. --skip-run re-evaluates the .sph files already there; --jitter J sets the
# vertex jitter in voxels (0: none); --check-intersections adds an exact self-intersection test
# of each mesh (also with --skip-run); --jobs N runs N objects at a time (default 1: one after
# another; the toolkit is single-threaded). Each run is also recorded in NAME.run.json, which
# --skip-run reads.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
src="${TOOLKIT_SRC:-}"
pass=()
vols=()
while [ $# -gt 0 ]; do
    case "$1" in
        --src) src="$2"; shift 2 ;;
        --skip-run|--check-intersections) pass+=("$1"); shift ;;
        --jitter|--jobs|--depth) pass+=("$1" "$2"); shift 2 ;;
        *) vols+=("$1"); shift ;;
    esac
done
if [ -z "$src" ]; then
    echo "toolkit: give the toolkit's source (TOOLKIT_SRC=DIR or --src DIR)" >&2
    exit 2
fi
build="${TOOLKIT_BUILD:-/tmp/spheretree-build}"
mkdir -p "$build"
commit="unknown"
if git --git-dir="$src" rev-parse --verify -q HEAD >/dev/null 2>&1 && [ ! -f "$src/CMakeLists.txt" ]; then
    commit=$(git --git-dir="$src" rev-parse HEAD)
    echo "toolkit: exporting $src at $commit to $build/src" >&2
    rm -rf "$build/src"
    mkdir -p "$build/src"
    git --git-dir="$src" archive HEAD | tar -x -C "$build/src"
    src="$build/src"
elif git -C "$src" rev-parse --verify -q HEAD >/dev/null 2>&1; then
    commit=$(git -C "$src" rev-parse HEAD)
fi
commit="${TOOLKIT_COMMIT:-$commit}"
echo "toolkit: cmake build of $src (commit $commit) in $build/obj" >&2
nice -n 10 cmake -S "$src" -B "$build/obj" -DCMAKE_BUILD_TYPE=Release >"$build/cmake.log" 2>&1 \
    || { tail -20 "$build/cmake.log" >&2; exit 1; }
nice -n 10 cmake --build "$build/obj" --target makeTreeMedial -j "$(nproc)" >"$build/build.log" 2>&1 \
    || { tail -40 "$build/build.log" >&2; exit 1; }
bin="$build/obj/makeTreeMedial"

venv="$root/target/toolkit-venv"
if [ ! -x "$venv/bin/python" ]; then
    echo "toolkit: creating $venv" >&2
    python3 -m venv "$venv"
fi
if ! "$venv/bin/python" -c "import numpy, skimage" 2>/dev/null; then
    "$venv/bin/pip" install --quiet --disable-pip-version-check numpy scikit-image
fi
echo "toolkit: sphere_excess self-test" >&2
"$venv/bin/python" benches/sphere_excess.py --selftest >&2

if [ ${#vols[@]} -eq 0 ]; then
    data="$root/../shared/data"
    vols=("$data/dgtal/Al.100.vol" "$data/dgtal/bunny-128.vol" "$data/volgallery/dragon-128.vol")
fi
out="$root/target/toolkit"
for ((i = 0; i < ${#pass[@]}; i++)); do
    if [ "${pass[$i]}" = "--depth" ] && [ "${pass[$((i + 1))]}" != 3 ]; then
        out="$out/depth${pass[$((i + 1))]}"
    fi
done
exec nice -n 10 "$venv/bin/python" benches/toolkit.py --bin "$bin" --out-dir "$out" \
    --commit "$commit" ${pass[@]+"${pass[@]}"} "${vols[@]}"
