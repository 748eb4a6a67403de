"""Probe (session 50): the RMS error of a policy at reference states, split by the nominal allocation.

    python3 docs/probes/s50-ref-split.py WEIGHTS.safetensors FILE:KIND ...

FILE and KIND as in s50-ft-ref.py; the last 30 000 rows of each file are scored: the collective [N]
and the roll, pitch and yaw torque [mN m] of the thrust error, and the SD of the labels' own.
The hexacopter's geometry at the nominal arm is hard-coded. Needs torch, safetensors, numpy."""
import sys, numpy as np, torch, math
sys.path.insert(0, "tools")
from load_policy import SamaPolicy
p = SamaPolicy(sys.argv[1])
ang=[math.radians(a) for a in [0,60,120,180,240,300]]; spin=[1,-1,1,-1,1,-1]; l=0.165; k=0.016
M=torch.tensor([[1.0]*6,[l*math.sin(a) for a in ang],[-l*math.cos(a) for a in ang],[k*s for s in spin]])
for f,kind in [(a.split(":")[0],a.split(":")[1]) for a in sys.argv[2:]]:
    d = torch.tensor(np.fromfile(f, dtype=np.float32).reshape(-1, 331))[-30000:]
    obs,u = d[:,:312], d[:,325:]
    with torch.no_grad():
        z = p.encode(d[:,312:325]) if kind=="e" else d[:,312:320]
        pred = p.act_mean + p.act_std*p.pi(torch.cat([(obs-p.obs_mean)/p.obs_std, z],1))
    err = (pred-u) @ M.T
    rms = err.pow(2).mean(0).sqrt()
    print(f, kind, "RMS error: collective %.3f N, tau_x %.1f, tau_y %.1f, tau_z %.2f mN m" % (rms[0], 1e3*rms[1], 1e3*rms[2], 1e3*rms[3]))
    lab = u @ M.T
    print("   label SD: collective %.3f N, tau_x %.1f, tau_y %.1f, tau_z %.2f mN m" % tuple(v*s for v,s in zip(lab.std(0).tolist(),[1,1e3,1e3,1e3])))
