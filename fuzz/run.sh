#!/usr/bin/env bash
# Runs every fuzz target for SECONDS (default 600) each, JOBS (default 2) at a time, on a
# working copy of the seed corpus (fuzz/corpus-work, not committed). Needs cargo-fuzz
# (`cargo install cargo-fuzz`) and the nightly toolchain, or a stable one with
# RUSTC_BOOTSTRAP=1 (used when `cargo +nightly` is not installed: the sanitizer flags are
# nightly-only, the runtime ships with stable). Crashes land in fuzz/artifacts/T/;
# copy each into fuzz/corpus/T/, which tests/fuzz_corpus.rs replays in `cargo test`. The last stats line of every target
# is printed at the end (execs, coverage, corpus size). The per-input timeout is 60 s: a mesh
# input is voxelized, built (tight tree) and verified under the sanitizer, 3 s on a quiet
# machine, and a loaded one ran past 10 s without a hang.
set -euo pipefail
cd "$(dirname "$0")"
SECONDS_EACH=${1:-600}
JOBS=${JOBS:-2}
LOGS=${LOGS:-logs}
if cargo +nightly --version >/dev/null 2>&1; then
  FUZZ=(cargo +nightly fuzz)
else
  export RUSTC_BOOTSTRAP=1
  FUZZ=(cargo fuzz)
fi
TARGETS=${TARGETS:-$("${FUZZ[@]}" list)}
mkdir -p "$LOGS"
"${FUZZ[@]}" build
run_one() {
  t=$1
  mkdir -p corpus-work/$t
  cp -n corpus/$t/* corpus-work/$t/ 2>/dev/null || true
  nice -n 10 $FUZZ_CMD run "$t" corpus-work/$t -- \
    -max_total_time="$SECONDS_EACH" -timeout=60 -rss_limit_mb=2048 -max_len=65536 \
    -print_final_stats=1 > "$LOGS/$t.log" 2>&1 || echo "$t: FAILED (see $LOGS/$t.log)"
}
export -f run_one
export SECONDS_EACH LOGS
export FUZZ_CMD="${FUZZ[*]}"
printf '%s\n' $TARGETS | xargs -P "$JOBS" -I{} bash -c 'run_one {}'
for t in $TARGETS; do
  echo "== $t: $(grep -E '^#[0-9]+' "$LOGS/$t.log" | tail -1)"
  grep -E '^stat::number_of_executed_units|^stat::peak_rss_mb' "$LOGS/$t.log" || true
done
