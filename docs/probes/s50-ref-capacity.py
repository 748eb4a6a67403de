"""Probe (session 50): how well any network fits the expert at reference states, given z or the whole e.

    python3 docs/probes/s50-ref-capacity.py EPOCHS   # reads /tmp/ref_train2.bin and runs/s49-default

Fresh 256 x 256 ReLU MLPs on [o_r, z = mu(e)] and on [o_r, e_n] (the run's normalizations), Adam at
1e-3 and 1e-4 for the last 2 epochs, the last 36 000 rows held out and scored as s50-ref-split.py.
Edit the two paths for another run or label file. Needs torch, safetensors, numpy."""
import sys, numpy as np, torch, math
sys.path.insert(0, "tools")
from load_policy import SamaPolicy
torch.manual_seed(0)
p = SamaPolicy("runs/s49-default/weights.safetensors")
d = torch.tensor(np.fromfile("/tmp/ref_train2.bin", dtype=np.float32).reshape(-1, 331))
obs, e, u = d[:,:312], d[:,312:325], d[:,325:]
ang=[math.radians(a) for a in [0,60,120,180,240,300]]; spin=[1,-1,1,-1,1,-1]; l=0.165; k=0.016
M=torch.tensor([[1.0]*6,[l*math.sin(a) for a in ang],[-l*math.cos(a) for a in ang],[k*s for s in spin]])
with torch.no_grad():
    on = (obs-p.obs_mean)/p.obs_std
    en = (e-p.env_mean)/p.env_std
    z = p.encode(e)
    y = (u-p.act_mean)/p.act_std
nv = 36000
for name, x in [("z (8)", torch.cat([on,z],1)), ("e (13)", torch.cat([on,en],1))]:
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1],256), torch.nn.ReLU(), torch.nn.Linear(256,256), torch.nn.ReLU(), torch.nn.Linear(256,6))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    X, Y, VX, VY = x[:-nv], y[:-nv], x[-nv:], y[-nv:]
    for ep in range(int(sys.argv[1])):
        if ep == int(sys.argv[1]) - 3:
            for g in opt.param_groups: g['lr'] = 1e-4
        perm = torch.randperm(len(X))
        for i in range(0, len(X), 256):
            b = perm[i:i+256]
            loss = ((net(X[b]) - Y[b])**2).mean(); opt.zero_grad(); loss.backward(); opt.step()
    with torch.no_grad():
        err = ((net(VX)-VY)*p.act_std) @ M.T
    r = err.pow(2).mean(0).sqrt()
    print(name, "held-out RMS: collective %.3f N, tau_x %.1f, tau_y %.1f, tau_z %.2f mN m" % (r[0], 1e3*r[1], 1e3*r[2], 1e3*r[3]), flush=True)
