"""avg.py RUN KEEP_DIR FIRST LAST OUT_RUN: OUT_RUN = a copy of RUN whose pi is the mean of pi
over the Phase-2 iterations FIRST..LAST (their checkpoint weights in KEEP_DIR); the rest of the
file (phi, mu, norms, metadata) is the final one's."""
import json, shutil, struct, sys
import numpy as np
from safetensors.numpy import load_file, save_file

run, keep, first, last, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
final_path = f"{run}/weights.safetensors"
with open(final_path, "rb") as f:
    n = struct.unpack("<Q", f.read(8))[0]
    meta = json.loads(f.read(n)).get("__metadata__", {})
final = load_file(final_path)
acc = None
for k in range(first, last + 1):
    w = load_file(f"{keep}/phase2-{k}.safetensors")
    pi = {n: w[n].astype(np.float64) for n in w if n.startswith("pi.")}
    acc = pi if acc is None else {n: acc[n] + pi[n] for n in acc}
cnt = last - first + 1
out_t = dict(final)
for n in acc:
    out_t[n] = (acc[n] / cnt).astype(np.float32)
shutil.rmtree(out, ignore_errors=True)
shutil.copytree(run, out, ignore=shutil.ignore_patterns("checkpoint"))
save_file(out_t, f"{out}/weights.safetensors", metadata=meta)
print(out, sorted(acc)[:3], cnt)
