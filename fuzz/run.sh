#!/usr/bin/env bash
# Runs every fuzz target for SECONDS (default 600) each, JOBS (default 2) at a time, on a
# working copy of the seed corpus (fuzz/corpus-work, not committed). Needs the nightly
# toolchain and cargo-fuzz (`cargo install cargo-fuzz`). Crashes land in fuzz/artifacts/T/;
# copy each into fuzz/corpus/T/, which tests/fuzz_corpus.rs replays in `cargo test`. The last stats line of every target
# is printed at the end (execs, coverage, corpus size).
set -euo pipefail
cd "$(dirname "$0")"
SECONDS_EACH=${1:-600}
JOBS=${JOBS:-2}
LOGS=${LOGS:-logs}
TARGETS=${TARGETS:-$(cargo +nightly fuzz list)}
mkdir -p "$LOGS"
cargo +nightly fuzz build
run_one() {
  t=$1
  mkdir -p corpus-work/$t
  cp -n corpus/$t/* corpus-work/$t/ 2>/dev/null || true
  nice -n 10 cargo +nightly fuzz run "$t" corpus-work/$t -- \
    -max_total_time="$SECONDS_EACH" -timeout=10 -rss_limit_mb=2048 -max_len=65536 \
    -print_final_stats=1 > "$LOGS/$t.log" 2>&1 || echo "$t: FAILED (see $LOGS/$t.log)"
}
export -f run_one
export SECONDS_EACH LOGS
printf '%s\n' $TARGETS | xargs -P "$JOBS" -I{} bash -c 'run_one {}'
for t in $TARGETS; do
  echo "== $t: $(grep -E '^#[0-9]+' "$LOGS/$t.log" | tail -1)"
  grep -E '^stat::number_of_executed_units|^stat::peak_rss_mb' "$LOGS/$t.log" || true
done
