#!/bin/bash
# copy_without_phase2.sh SRC DST: a copy of the run directory SRC without its Phase 2 (the
# Phase-2 checkpoint files, summary.json and the Phase-2 lines of metrics.jsonl removed), so that
# `sama train --resume DST` trains Phase 2 again from SRC's Phase 1 — e.g. after editing the
# [phase2] section of DST/config.toml, or with another build, to compare the two.
set -euo pipefail
if [ $# -ne 2 ]; then
  echo "usage: $0 SRC DST" >&2
  exit 2
fi
if [ -e "$2" ]; then
  echo "$2 exists: give a new directory" >&2
  exit 2
fi
cp -r "$1" "$2"
rm -f "$2"/checkpoint/phase2* "$2"/summary.json
grep -v '"phase":2' "$1"/metrics.jsonl > "$2"/metrics.jsonl || true
