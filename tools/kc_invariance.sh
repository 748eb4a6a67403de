#!/bin/bash
# kc_invariance.sh RUN [SCRATCH]: does Phase 2 give the same weights whatever gemm's block size kc?
#
# gemm-common sizes kc from the L1 cache's associativity (its `kernel_params`), so a sum over
# more than 512 terms rounds differently from one CPU to another (docs/adaptation.md, "The same
# bits on every CPU"). This builds this checkout's `sama` against a scratch copy of gemm-common
# 0.19.0 that reads the associativity from SAMA_TEST_L1_ASSOC (a scratch git worktree of HEAD,
# with [patch.crates-io]; nothing in this checkout changes), trains Phase 2 of RUN again (RUN's
# Phase 1, a small Phase 2: 2 iterations of 4 rollouts and 100 steps, one fine-tuning iteration)
# at the machine's associativity and at 8, and prints both weights' md5. The same md5 twice: kc
# does not reach the weights. Needs a run directory with Phase 1 done (e.g. `sama train --phase 1`)
# and the crate in cargo's registry (any build of this workspace puts it there). The build takes
# minutes; the target directory is SCRATCH/target (default SCRATCH: /tmp/sama-kc).
set -euo pipefail
if [ $# -lt 1 ] || [ ! -f "$1/checkpoint/phase1.json" ]; then
  echo "usage: $0 RUN [SCRATCH]  (RUN: a run directory with Phase 1 done)" >&2
  exit 2
fi
run=$(cd "$1" && pwd)
top=$(git rev-parse --show-toplevel)
scratch=${2:-/tmp/sama-kc}
mkdir -p "$scratch"
scratch=$(cd "$scratch" && pwd)
src=$(ls -d "${CARGO_HOME:-$HOME/.cargo}"/registry/src/*/gemm-common-0.19.0 | head -n 1)
rm -rf "$scratch/gemm-common" && cp -r "$src" "$scratch/gemm-common" && chmod -R u+w "$scratch/gemm-common"
python3 - "$scratch/gemm-common/src/cache.rs" <<'PY'
import sys
p = sys.argv[1]
s = open(p).read()
old = "    let info = *CACHE_INFO;\n"
new = """    let mut info = *CACHE_INFO;
    #[cfg(feature = "std")]
    if let Some(a) = std::env::var("SAMA_TEST_L1_ASSOC").ok().and_then(|v| v.parse().ok()) {
        info[0].associativity = a;
    }
"""
assert s.count(old) == 1, "gemm-common's kernel_params is not the one this script patches"
open(p, "w").write(s.replace(old, new))
PY
wt="$scratch/worktree"
git -C "$top" worktree remove --force "$wt" 2>/dev/null || rm -rf "$wt"
git -C "$top" worktree add --detach "$wt" HEAD >/dev/null
printf '\n[patch.crates-io]\ngemm-common = { path = "%s/gemm-common" }\n' "$scratch" >> "$wt/Cargo.toml"
(cd "$wt" && CARGO_TARGET_DIR="$scratch/target" cargo build --release -p sama-cli)
bin="$scratch/target/release/sama"
base="$scratch/base"
rm -rf "$base"
bash "$top/tools/copy_without_phase2.sh" "$run" "$base"
python3 - "$base/config.toml" <<'PY'
import re, sys
p = sys.argv[1]
head, p2 = open(p).read().split("[phase2]")
for key, value in [("iterations", 2), ("rollouts_per_iteration", 4), ("updates_per_iteration", 100),
                   ("eval_episodes", 1), ("finetune_iterations", 1), ("finetune_epochs", 2)]:
    p2, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", p2, flags=re.M)
    if n == 0:
        p2 = p2.replace("\n", f"\n{key} = {value}\n", 1)
open(p, "w").write(head + "[phase2]" + p2)
PY
sums=()
for assoc in machine 8; do
  d="$scratch/phase2-l1-$assoc"
  rm -rf "$d" && cp -r "$base" "$d"
  if [ "$assoc" = machine ]; then
    (cd "$top" && env -u SAMA_TEST_L1_ASSOC "$bin" train --resume "$d" > "$d.log" 2>&1)
  else
    (cd "$top" && SAMA_TEST_L1_ASSOC=$assoc "$bin" train --resume "$d" > "$d.log" 2>&1)
  fi
  sum=$(md5sum < "$d/weights.safetensors" | cut -d' ' -f1)
  sums+=("$sum")
  echo "L1 associativity $assoc: weights md5 $sum"
done
git -C "$top" worktree remove --force "$wt"
if [ "${sums[0]}" = "${sums[1]}" ]; then
  echo "the same weights: gemm's kc does not reach Phase 2"
else
  echo "different weights: some product in Phase 2 sums more than 512 terms"
  exit 1
fi
