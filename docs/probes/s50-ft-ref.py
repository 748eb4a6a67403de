"""Probe (session 50): pi_ref, a copy of a run's pi fine-tuned on expert labels at reference states.

    python3 docs/probes/s50-ft-ref.py RUN/weights.safetensors OUT.safetensors EPOCHS LR FILE:KIND ...

Each FILE is written by the patch's example (`ref_labels RUN FILE DEMOS FIRST_SEED heart
[expert|sama]`): f32 rows [o_r (312), e (13) or ẑ (8) and 5 zeros, u (6 rotor thrusts, N)].
KIND `e` encodes z = mu(e) from the row's e; `z` takes the row's ẑ. A tenth of each file is held
out; the RMS thrust error [N] on it is printed before and every 5 epochs. OUT is the run's file
with pi's tensors replaced (mu, phi and the normalizations kept). Needs torch, safetensors, numpy.
"""
import sys, copy, numpy as np, torch
sys.path.insert(0, "tools")
from load_policy import SamaPolicy
from safetensors.torch import load_file, save_file
from safetensors import safe_open
src, out, epochs, lr = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
files = sys.argv[5:]  # path:kind, kind = e or z
torch.manual_seed(0)
p = SamaPolicy(src)
Xs, Ys, Vx, Vy = [], [], [], []
with torch.no_grad():
    for fk in files:
        f, kind = fk.split(":")
        d = torch.tensor(np.fromfile(f, dtype=np.float32).reshape(-1, 331))
        obs, u = d[:, :312], d[:, 325:]
        z = p.encode(d[:, 312:325]) if kind == "e" else d[:, 312:320]
        x = torch.cat([(obs - p.obs_mean) / p.obs_std, z], dim=1)
        y = (u - p.act_mean) / p.act_std
        nv = len(d) // 10
        Xs.append(x[:-nv]); Ys.append(y[:-nv]); Vx.append(x[-nv:]); Vy.append(y[-nv:])
def rms(net, X, Y):
    with torch.no_grad():
        return (((net(X) - Y) * p.act_std) ** 2).mean().sqrt().item()
net = copy.deepcopy(p.pi)
print("before:", " ".join("%s %.4f N" % (f, rms(net, x, y)) for f, x, y in zip(files, Vx, Vy)))
X, Y = torch.cat(Xs), torch.cat(Ys)
opt = torch.optim.Adam(net.parameters(), lr=lr)
for ep in range(epochs):
    perm = torch.randperm(len(X))
    for i in range(0, len(X), 256):
        b = perm[i:i + 256]
        loss = ((net(X[b]) - Y[b]) ** 2).mean()
        opt.zero_grad(); loss.backward(); opt.step()
    if ep % 5 == 4 or ep == epochs - 1:
        print("epoch %d held-out:" % (ep + 1), " ".join("%.4f N" % rms(net, x, y) for x, y in zip(Vx, Vy)), flush=True)
t = load_file(src)
with safe_open(src, "pt") as f:
    meta = f.metadata()
for k, v in net.state_dict().items():
    t["pi." + k] = v.contiguous()
save_file(t, out, metadata=meta)
