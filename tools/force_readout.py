"""Would a linear read-out of the residual force help phi outside the training ranges?

    python tools/force_readout.py --train TRAIN.csv [...] --test TEST.csv [...]

Each CSV is a `sama simulate --controller sama --run RUN ... --out LOG.csv` log (state, rotor
thrusts f1..f6, z1..z8 = mu(e_t) from the true e, zhat1..zhat8 from phi). From every log it
computes the residual force of paper eq. 8 on the nominal mass, as phi's `pairs+force` rows hold
it (docs/adaptation.md):

    f_t = m_nom (v_t - v_{t-1}) / dt - (sum_i f_{t-1,i}) R(eta_{t-1}) z_W + m_nom g z_W,

averages it over the newest K steps, and fits by least squares on the --train logs (a) z from
[mean force, 1] alone and (b) the residual z - zhat from the same, i.e. a linear skip path added
to phi's output. It prints the pooled R² of zhat, of (a) and of zhat + (b), on the training and
on the test logs, for several K. The first second of every log (the hover, while the history
still holds its fill) is left out. Needs: numpy (and tools/latent_lag.py beside it).
"""
import argparse

import numpy as np

from latent_lag import pooled_r2  # tools/latent_lag.py: R² as `sama eval` reports it

DT_S = 0.002
G = 9.81
M_NOM_KG = 1.3  # the midpoint of the hexacopter's training range of the mass
SKIP_STEPS = 500  # 1 s
WINDOWS = [8, 32, 64, 128]


def columns(log, names):
    return np.stack([log[n] for n in names], axis=1)


def read(path):
    """(residual force per step, z, zhat) of one log."""
    log = np.genfromtxt(path, delimiter=",", names=True)
    v = columns(log, ["vx", "vy", "vz"])
    roll, pitch, yaw = log["roll"], log["pitch"], log["yaw"]
    # the body z axis in W for Z-Y-X Euler angles (docs/simulator.md)
    z_b = np.stack(
        [
            np.cos(yaw) * np.sin(pitch) * np.cos(roll) + np.sin(yaw) * np.sin(roll),
            np.sin(yaw) * np.sin(pitch) * np.cos(roll) - np.cos(yaw) * np.sin(roll),
            np.cos(pitch) * np.cos(roll),
        ],
        axis=1,
    )
    thrust = columns(log, [f"f{i}" for i in range(1, 7)]).sum(axis=1)
    force = np.zeros_like(v)
    force[1:] = (
        M_NOM_KG * (v[1:] - v[:-1]) / DT_S
        - thrust[:-1, None] * z_b[:-1]
        + M_NOM_KG * G * np.array([0.0, 0.0, 1.0])
    )
    z = columns(log, [f"z{i}" for i in range(1, 9)])
    zhat = columns(log, [f"zhat{i}" for i in range(1, 9)])
    return force, z, zhat


def newest_mean(force, k):
    """The mean of each step's newest k forces (fewer at the start), as [mean, 1] rows."""
    sums = np.vstack([np.zeros((1, 3)), np.cumsum(force, axis=0)])
    t = np.arange(len(force))
    first = np.maximum(0, t - k + 1)
    mean = (sums[t + 1] - sums[first]) / (t + 1 - first)[:, None]
    return np.hstack([mean, np.ones((len(mean), 1))])


def stacked(logs, k):
    """[mean force, 1], z and zhat of every log after its first second, stacked."""
    x = np.vstack([newest_mean(f, k)[SKIP_STEPS:] for f, _, _ in logs])
    z = np.vstack([z[SKIP_STEPS:] for _, z, _ in logs])
    zhat = np.vstack([h[SKIP_STEPS:] for _, _, h in logs])
    return x, z, zhat


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--train", nargs="+", required=True)
    parser.add_argument("--test", nargs="+", required=True)
    args = parser.parse_args()
    train = [read(p) for p in args.train]
    test = [read(p) for p in args.test]
    for k in WINDOWS:
        x, z, zhat = stacked(train, k)
        alone, *_ = np.linalg.lstsq(x, z, rcond=None)
        skip, *_ = np.linalg.lstsq(x, z - zhat, rcond=None)
        xt, zt, zhatt = stacked(test, k)
        print(
            f"K = {k:3d} steps: train R² zhat {pooled_r2(z, zhat):.3f}, force alone "
            f"{pooled_r2(z, x @ alone):.3f}, zhat + skip {pooled_r2(z, zhat + x @ skip):.3f} | "
            f"test R² zhat {pooled_r2(zt, zhatt):.3f}, force alone {pooled_r2(zt, xt @ alone):.3f}, "
            f"zhat + skip {pooled_r2(zt, zhatt + xt @ skip):.3f}"
        )


if __name__ == "__main__":
    main()
