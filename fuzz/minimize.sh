#!/usr/bin/env bash
# Folds what fuzz/run.sh found back into the committed corpus, kept small: for each target, a
# set-cover merge (libFuzzer -set_cover_merge) of fuzz/corpus/T and fuzz/corpus-work/T, inputs
# of at most MAX_LEN bytes (default 1024); the hand-written seeds (named files) stay, plus the
# KEEP (default 200) smallest files of the merge (named by their SHA-1, as libFuzzer does).
set -euo pipefail
cd "$(dirname "$0")"
KEEP=${KEEP:-200}
MAX_LEN=${MAX_LEN:-1024}
bin=target/$(rustc -vV | sed -n 's/^host: //p')/release
for t in ${TARGETS:-$(cargo +nightly fuzz list)}; do
  [ -d corpus-work/$t ] || continue
  tmp=$(mktemp -d)
  "$bin/$t" -set_cover_merge=1 -max_len="$MAX_LEN" "$tmp" corpus/$t corpus-work/$t > "$tmp.log" 2>&1
  # drop earlier merge results (40-hex names), keep the seeds
  find corpus/$t -regextype posix-extended -regex '.*/[0-9a-f]{40}' -delete
  ls -S -r "$tmp" > "$tmp.list"
  head -n "$KEEP" "$tmp.list" | while read -r f; do
    cmp -s "$tmp/$f" corpus/$t/"$f" 2>/dev/null || cp "$tmp/$f" corpus/$t/
  done
  # a merged copy of a seed is the seed
  for s in $(find corpus/$t -type f -regextype posix-extended ! -regex '.*/[0-9a-f]{40}'); do
    for h in $(find corpus/$t -regextype posix-extended -regex '.*/[0-9a-f]{40}'); do
      if cmp -s "$s" "$h"; then rm -f "$h"; fi
    done
  done
  echo "$t: $(ls corpus/$t | wc -l) files, $(du -s --apparent-size corpus/$t | cut -f1) KiB ($(tail -1 "$tmp.log"))"
  rm -rf "$tmp" "$tmp.log" "$tmp.list"
done
