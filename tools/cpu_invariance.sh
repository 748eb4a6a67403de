#!/bin/bash
# cpu_invariance.sh RUN [SCRATCH]: does Phase 2 give the same result on another CPU?
#
# Trains Phase 2 of RUN again at a small size (RUN's Phase 1; 2 iterations of 4 rollouts and 100
# updates, one fine-tuning iteration) with this checkout's release build, up to four times:
#   1. on this machine as it is;
#   2. with Linux reporting a Haswell's caches (L1d 32 KB 8-way, L2 256 KB 8-way, L3 8 MB 16-way:
#      files bound over /sys/devices/system/cpu/cpu*/cache in a private mount namespace). gemm
#      reads its block sizes, kc among them, from there (gemm-common's `cache_info`), so this
#      changes where every long sum is cut, with no other change;
#   3. as 2, under `qemu-x86_64 -cpu Haswell` (AVX2 and FMA, no AVX-512: gemm and burn-flex then
#      take their AVX2 kernels, as on a real Haswell or Zen 2). Skipped without qemu-user;
#   4. the aarch64 build (NEON kernels) under `qemu-aarch64`, where one is built (`rustup target
#      add aarch64-unknown-linux-gnu`, `apt-get install gcc-aarch64-linux-gnu`, then
#      `CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc cargo build --release
#      --target aarch64-unknown-linux-gnu -p sama-cli`, from this checkout: the script runs
#      whatever that path holds); skipped otherwise.
# Each time it prints the md5 of the weights and of metrics.jsonl less its wall times (the
# losses, the evaluations, R²). The same two md5s each time: the CPU reaches neither (docs/
# adaptation.md, "The same bits on every CPU"). Needs root (unshare, mount), python3, a run
# directory with Phase 1 done (e.g. `sama train --phase 1`) and `cargo build --release -p
# sama-cli` (or SAMA_BIN=another x86-64 build of it); qemu-user from Debian's packages for 3 and
# 4 (`apt-get install qemu-user`). Steps 1 and 2 take seconds, 3 and 4 about 6 minutes each
# (the emulator is ~100× slower).
set -euo pipefail
if [ $# -lt 1 ] || [ ! -f "$1/checkpoint/phase1.json" ]; then
  echo "usage: $0 RUN [SCRATCH]  (RUN: a run directory with Phase 1 done)" >&2
  exit 2
fi
run=$(cd "$1" && pwd)
top=$(git rev-parse --show-toplevel)
bin=${SAMA_BIN:-$top/target/release/sama}
[ -x "$bin" ] || { echo "no $bin: run cargo build --release -p sama-cli first" >&2; exit 2; }
scratch=${2:-/tmp/sama-cpu}
mkdir -p "$scratch"
scratch=$(cd "$scratch" && pwd)

# The Haswell's caches, as Linux would report them.
fake="$scratch/haswell-cache"
mkdir -p "$fake"
for entry in index0/size:32K index0/ways_of_associativity:8 index0/number_of_sets:64 \
             index2/size:256K index2/ways_of_associativity:8 index2/number_of_sets:512 \
             index3/size:8192K index3/ways_of_associativity:16 index3/number_of_sets:8192; do
  echo "${entry#*:}" > "$fake/$(echo "${entry%%:*}" | tr / _)"
done
cat > "$scratch/with-haswell-cache.sh" <<EOF
#!/bin/bash
set -e
for cache in /sys/devices/system/cpu/cpu[0-9]*/cache; do
  for file in $fake/*; do
    name=\$(basename "\$file")
    mount --bind "\$file" "\$cache/\${name/_//}"
  done
done
exec "\$@"
EOF
chmod +x "$scratch/with-haswell-cache.sh"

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

cpus=("this machine" "Haswell caches")
wrap=("" "unshare -m $scratch/with-haswell-cache.sh")
bins=("$bin" "$bin")
arm="$top/target/aarch64-unknown-linux-gnu/release/sama"
if command -v qemu-x86_64 > /dev/null; then
  cpus+=("Haswell caches + qemu -cpu Haswell")
  wrap+=("unshare -m $scratch/with-haswell-cache.sh qemu-x86_64 -cpu Haswell")
  bins+=("$bin")
  if [ -x "$arm" ] && [ -z "${SAMA_BIN:-}" ]; then
    cpus+=("aarch64 under qemu")
    wrap+=("qemu-aarch64 -L /usr/aarch64-linux-gnu")
    bins+=("$arm")
  else
    echo "no aarch64 build ($arm): aarch64 is skipped" >&2
  fi
else
  echo "no qemu-x86_64 (apt-get install qemu-user): the emulated CPUs are skipped" >&2
fi
first=""
for i in "${!cpus[@]}"; do
  d="$scratch/phase2-$i"
  rm -rf "$d" && cp -r "$base" "$d"
  start=$(date +%s)
  # qemu warns about every host CPU feature its TCG lacks; those lines go to the log.
  (cd "$top" && ${wrap[$i]} "${bins[$i]}" train --resume "$d" > "$d.log" 2>&1)
  weights=$(md5sum < "$d/weights.safetensors" | cut -d' ' -f1)
  metrics=$(python3 -c '
import json, sys
for line in open(sys.argv[1]):
    m = json.loads(line)
    print(json.dumps({k: v for k, v in m.items() if not k.endswith("_s")}, sort_keys=True))
' "$d/metrics.jsonl" | md5sum | cut -d' ' -f1)
  echo "${cpus[$i]}: weights md5 $weights, metrics md5 $metrics ($(( $(date +%s) - start )) s)"
  first=${first:-"$weights $metrics"}
  if [ "$weights $metrics" != "$first" ]; then
    echo "different results: the CPU reaches Phase 2 (compare $scratch/phase2-*/metrics.jsonl)"
    exit 1
  fi
done
echo "the same weights and metrics: neither gemm's block sizes nor the instruction set reach Phase 2"
