"""Least-squares linear estimators of z from phi's own training data: a yardstick for phi.

    python tools/latent_probe.py RUN_DIR LOG.csv [LOG.csv ...] [--thrust-limits LO,HI]

RUN_DIR is a run after Phase 2: its checkpoint/phase2-data-*.bin hold every rollout phi was
trained on (per step the normalized history row u_t = (x_n, a_n) and the target z_t = mu(e_t)),
and its weights.safetensors the normalizations norm.obs and norm.act (of a `pairs+force` run
only the pair (x_n, a_n) of each row is used). On all of those rollouts
the tool fits z_t ≈ W f_t by least squares, with features of the same window phi reads (the
rows of steps < t, the episode's fill row before step 0):

    row     the newest row u_{t-1} (and a constant)
    means   + the means of the last 16, 64 and 256 rows (32, 128, 512 ms at 2 ms)
    rates   + (u_{t-1} - u_{t-1-k}) * 50 / k, k = 1, 4, 16, of the velocity, attitude and rate
            entries (finite-difference rates of the normalized state, times 0.1 s / 2 ms)
    both    means and rates

Each LOG.csv is a `sama simulate --controller sama --run RUN_DIR ... --out LOG.csv` log; its
rows are rebuilt from the state columns and the rotor thrusts f1.. (clipped to the thrust
limits, default 0,8 N: the hexacopter's), and the tool prints for every log the R² of phi's
ẑ (the zhat columns) and of each linear estimator (pooled over the dimensions, as `sama eval`
reports it), then the means. A linear estimator that scores like phi says how much of phi's
estimate a window average already gives; where it scores higher, phi has room to learn.
It also prints, per convolution of phi, how many channels are never active (ReLU at 0) on the
training windows. Needs: numpy.
"""
import glob
import json
import struct
import sys

import numpy as np

STATE = "px py pz vx vy vz roll pitch yaw wx wy wz".split()
N_STATE = len(STATE)
HISTORY = 400
MEANS = (16, 64, 256)
RATES = (1, 4, 16)
RATE_GAIN = 50.0  # 0.1 s over the 2 ms step
KINDS = {"row": (), "means": ("means",), "rates": ("rates",), "both": ("means", "rates")}


def read_safetensors(path):
    """The tensors of a safetensors file as numpy arrays."""
    with open(path, "rb") as f:
        raw = f.read()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8 : 8 + n])
    dtypes = {"F32": "<f4", "F64": "<f8"}
    out = {}
    for name, t in header.items():
        if name == "__metadata__" or t["dtype"] not in dtypes:
            continue
        s, e = t["data_offsets"]
        out[name] = np.frombuffer(raw[8 + n + s : 8 + n + e], dtypes[t["dtype"]]).reshape(
            t["shape"]
        )
    return out


def read_rollouts(path):
    """(fill, rows, z) per rollout of a checkpoint/phase2-data-*.bin (Rollouts::to_bytes)."""
    with open(path, "rb") as f:
        raw = f.read()
    row_len, count = (int(v) for v in np.frombuffer(raw[8:24], "<u8"))
    lens = np.frombuffer(raw[24 : 24 + 8 * count], "<u8").astype(int)
    values = np.frombuffer(raw[24 + 8 * count :], "<f4")
    steps = int(lens.sum())
    fills = values[: count * row_len].reshape(count, row_len)
    rows = values[count * row_len : (count + steps) * row_len].reshape(steps, row_len)
    z = values[(count + steps) * row_len :].reshape(steps, -1)
    starts = np.concatenate([[0], np.cumsum(lens)])
    return [
        (fills[r], rows[starts[r] : starts[r + 1]], z[starts[r] : starts[r + 1]])
        for r in range(count)
    ]


def features(fill, rows, kind):
    """f_t for every step t from the rows of steps < t (the fill row before step 0)."""
    steps = len(rows)
    # pad[HISTORY + t] is the row of step t - 1
    pad = np.vstack([np.repeat(fill[None], HISTORY + 1, axis=0), rows[:-1]]).astype(np.float64)
    newest = pad[HISTORY : HISTORY + steps]
    out = [newest, np.ones((steps, 1))]
    if "means" in KINDS[kind]:
        csum = np.vstack([np.zeros((1, pad.shape[1])), np.cumsum(pad, axis=0)])
        for k in MEANS:
            newer = csum[HISTORY + 1 : HISTORY + 1 + steps]
            out.append((newer - csum[HISTORY + 1 - k : HISTORY + 1 + steps - k]) / k)
    if "rates" in KINDS[kind]:
        for k in RATES:
            older = pad[HISTORY - k : HISTORY + steps - k]
            out.append((newest - older)[:, 3:N_STATE] * (RATE_GAIN / k))
    return np.hstack(out)


def log_episode(path, norm, limits):
    """(fill, rows, z, ẑ) of a `sama simulate --controller sama --out` log."""
    a = np.genfromtxt(path, delimiter=",", names=True)
    names = a.dtype.names
    if "zhat1" not in names:
        sys.exit(f"{path}: no zhat columns (log a `sama` controller with --out)")
    rotors = sum(1 for n in names if n.startswith("f") and n[1:].isdigit())
    dims = sum(1 for n in names if n.startswith("zhat"))
    x = np.stack([a[c] for c in STATE], axis=1)
    f = np.clip(np.stack([a[f"f{i}"] for i in range(1, rotors + 1)], axis=1), *limits)
    rows = np.hstack(
        [(x - norm["obs_mean"]) / norm["obs_std"], (f - norm["act_mean"]) / norm["act_std"]]
    )
    fill = np.concatenate([rows[0, :N_STATE], np.zeros(rotors)])
    z = np.stack([a[f"z{d}"] for d in range(1, dims + 1)], axis=1)
    zhat = np.stack([a[f"zhat{d}"] for d in range(1, dims + 1)], axis=1)
    return fill, rows, z, zhat


def phi_activity(w, data, every=25):
    """Per convolution of phi, the share of windows in which each channel is active (> 0), over
    every `every`-th window of every tenth rollout (PyTorch's layout, newest row first)."""
    convs = sorted(k[:-7] for k in w if k.startswith("phi.conv.") and k.endswith(".weight"))
    active = [[] for _ in convs]
    for fill, rows, _ in data[::10]:
        h = np.vstack([np.repeat(fill[None], HISTORY, axis=0), rows]).astype(np.float64)
        for name in ("phi.mlp.0", "phi.mlp.2"):
            h = np.maximum(0.0, h @ w[f"{name}.weight"].T + w[f"{name}.bias"])
        for t in range(HISTORY, len(h), every):
            x = h[t - HISTORY : t][::-1].T
            for l, name in enumerate(convs):
                weight, bias = w[f"{name}.weight"], w[f"{name}.bias"]
                k = weight.shape[2]
                taps = np.arange((x.shape[1] - k) // 4 + 1)[:, None] * 4 + np.arange(k)[None]
                x = np.maximum(0.0, np.einsum("oik,ilk->ol", weight, x[:, taps]) + bias[:, None])
                active[l].append((x > 0).mean(axis=1))
    return [(name, np.mean(a, axis=0)) for name, a in zip(convs, active)]


def pooled_r2(z, estimate):
    """1 - sum of squared errors / total sum of squares, over all dimensions at once."""
    return 1.0 - ((z - estimate) ** 2).sum() / ((z - z.mean(axis=0)) ** 2).sum()


def main(run, logs, limits):
    w = read_safetensors(f"{run}/weights.safetensors")
    norm = {
        "obs_mean": w["norm.obs.mean"][:N_STATE],
        "obs_std": w["norm.obs.std"][:N_STATE],
        "act_mean": w["norm.act.mean"],
        "act_std": w["norm.act.std"],
    }
    files = sorted(glob.glob(f"{run}/checkpoint/phase2-data-*.bin"))
    if not files:
        sys.exit(f"{run}/checkpoint: no phase2-data-*.bin (a run after Phase 2 keeps them)")
    # the pair (x_n, a_n) of each row (a `pairs+force` run's rows hold the residual force after it)
    pair = N_STATE + len(norm["act_mean"])
    full = [r for path in files for r in read_rollouts(path)]
    data = [(f[:pair], r[:, :pair], z) for f, r, z in full]
    episodes = [log_episode(path, norm, limits) for path in logs]
    steps = sum(len(rows) for _, rows, _ in data)
    print(f"fitted on {len(data)} rollouts, {steps} steps ({len(files)} files)")
    print("R² of:  phi    " + " ".join(f"{k:>7}" for k in KINDS))
    table = [[pooled_r2(z, zhat)] for _, _, z, zhat in episodes]
    mse = []
    for kind in KINDS:
        x = np.vstack([features(fill, rows, kind) for fill, rows, _ in data])
        y = np.vstack([z for _, _, z in data])
        weights = np.linalg.lstsq(x, y, rcond=None)[0]
        mse.append(((x @ weights - y) ** 2).mean())
        for row, (fill, rows, z, _) in zip(table, episodes):
            row.append(pooled_r2(z, features(fill, rows, kind) @ weights))
    for path, row in zip(logs, table):
        print(path, " ".join(f"{v:7.3f}" for v in row))
    print("mean:  ", " ".join(f"{v:7.3f}" for v in np.mean(table, axis=0)))
    print("MSE on the training rollouts:", ", ".join(f"{k} {m:.3f}" for k, m in zip(KINDS, mse)))
    for name, share in phi_activity(w, full):
        dead, rare = (share == 0).sum(), ((share > 0) & (share < 0.05)).sum()
        print(f"{name}: {dead} of {len(share)} channels never active, {rare} active in < 5 %")


if __name__ == "__main__":
    args = sys.argv[1:]
    limits = (0.0, 8.0)
    if "--thrust-limits" in args:
        i = args.index("--thrust-limits")
        limits = tuple(float(v) for v in args[i + 1].split(","))
        del args[i : i + 2]
    if len(args) < 2:
        sys.exit(__doc__)
    main(args[0], args[1:], limits)
