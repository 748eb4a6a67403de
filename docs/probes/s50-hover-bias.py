"""Probe (session 50): pi's thrust and torque error at the exact hover equilibrium.

    python3 docs/probes/s50-hover-bias.py RUN/weights.safetensors

Nominal e with the mass 1.0 … 1.6 kg, the vehicle at rest on a reference at rest (x = x_ref): the
expert there commands m g / 6 per rotor and no torque. Prints pi's (true z) collective error [N] and its
roll, pitch and yaw torque [mN m] (the hexacopter's geometry hard-coded). Needs torch, safetensors."""
import sys, torch
sys.path.insert(0, "tools")
from load_policy import SamaPolicy
p = SamaPolicy(sys.argv[1])
nom = torch.tensor([1.3, 8.2e-3, 8.2e-3, 12.5e-3, 0.1, 1e-4, 0.165, 0,0,0, 0,0,0], dtype=torch.float32)
import math
ang = [0,60,120,180,240,300]; l=0.165; kap=0.016; spin=[1,-1,1,-1,1,-1]
def torques(f, l):
    tx = sum(fi*l*math.sin(math.radians(a)) for fi,a in zip(f,ang))
    ty = sum(-fi*l*math.cos(math.radians(a)) for fi,a in zip(f,ang))
    tz = sum(fi*kap*s for fi,s in zip(f,spin))
    return sum(f), tx, ty, tz
for m in [1.0, 1.1, 1.3, 1.5, 1.6]:
  for fz in [0.0]:
    e = nom.clone(); e[0]=m
    x = torch.zeros(1,12); x[0,2]=1.0
    w = torch.zeros(1,25,12); w[0,:,2]=1.0
    o = p.observation(x, w)
    with torch.no_grad(): a = p(o, e[None])[0].tolist()
    F,tx,ty,tz = torques(a, e[6].item())
    print(f"m={m}: thrust err {F-m*9.81:+.4f} N, tau {tx*1e3:+.2f} {ty*1e3:+.2f} {tz*1e3:+.3f} mNm; rotors {[round(v,3) for v in a]}")
