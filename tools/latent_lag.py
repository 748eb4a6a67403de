"""How far phi's estimate is from an oracle that knows z a little late.

    python tools/latent_lag.py LOG.csv [LOG.csv ...]

Each LOG.csv is a `sama simulate --controller sama --run RUN ... --out LOG.csv` log (it has the
columns z1..z8 = mu(e_t) from the true e, and zhat1..zhat8 from phi). For every log it prints
the R² of ẑ against z (pooled over the 8 dimensions, as `sama eval` reports it) and the R² that
z itself would reach as an estimate if it were d seconds late, z(t - d), for d from 20 ms to
0.4 s (the first d steps hold z(0)); then the means over the logs. Under a parameter process
that switches some entry of e every few hundred milliseconds, R² is bounded by how quickly any
estimator can see a switch, and the lagged oracle says which lag a given R² needs.
Needs: numpy.
"""
import csv
import sys

import numpy as np

DT_S = 0.002  # the simulator's step (the log has one row per step)
LAGS_S = [0.02, 0.05, 0.1, 0.2, 0.4]


def pooled_r2(z, estimate):
    """1 - sum of squared errors / total sum of squares, over all dimensions at once."""
    return 1.0 - ((z - estimate) ** 2).sum() / ((z - z.mean(axis=0)) ** 2).sum()


def lagged(z, steps):
    """z delayed by `steps` rows, the first rows holding z[0]."""
    return np.vstack([np.repeat(z[:1], steps, axis=0), z[:-steps]])


def load(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "zhat1" not in rows[0]:
        sys.exit(f"{path}: no zhat columns (log a `sama` controller with --out)")
    dims = sum(1 for k in rows[0] if k.startswith("zhat"))
    z = np.array([[float(r[f"z{d}"]) for d in range(1, dims + 1)] for r in rows])
    zhat = np.array([[float(r[f"zhat{d}"]) for d in range(1, dims + 1)] for r in rows])
    return z, zhat


def main(paths):
    print("R² of:", "phi " + " ".join(f"z(t-{d:g}s)" for d in LAGS_S))
    table = []
    for path in paths:
        z, zhat = load(path)
        row = [pooled_r2(z, zhat)] + [
            pooled_r2(z, lagged(z, int(round(d / DT_S)))) for d in LAGS_S
        ]
        table.append(row)
        print(path, " ".join(f"{v:7.3f}" for v in row))
    print("mean: ", " ".join(f"{v:7.3f}" for v in np.mean(table, axis=0)))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
