"""How far phi's estimate is from an oracle that knows z a little late.

    python tools/latent_lag.py LOG.csv [LOG.csv ...]

Each LOG.csv is a `sama simulate --controller sama --run RUN ... --out LOG.csv` log (it has the
columns z1..z8 = mu(e_t) from the true e, and zhat1..zhat8 from phi). For every log it prints
the R² of ẑ against z (pooled over the 8 dimensions, as `sama eval` reports it) and the R² that
z itself would reach as an estimate if it were d seconds late, z(t - d), for d from 20 ms to
0.4 s (the first d steps hold z(0)); then the means over the logs. Under a parameter process
that switches some entry of e every few hundred milliseconds, R² is bounded by how quickly any
estimator can see a switch, and the lagged oracle says which lag a given R² needs.

    python tools/latent_lag.py --run RUN_DIR LOG.csv [LOG.csv ...]

adds oracles that are late by group of e: mu (the run's weights.safetensors) applied to the
log's true e with the wrench (f_ext, tau_ext) on time and the model entries (mass, inertia,
drag, arm) late by d, or held at the training midpoint (an estimator that never learns them),
or with the mass alone on time; and with the external torque or force alone late (the rest on
time). They say which entries an estimate must see how soon.
Needs: numpy (and with --run, torch and safetensors for tools/load_policy.py).
"""
import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from sama_log import read_latents  # noqa: E402

DT_S = 0.002  # the simulator's step (the log has one row per step)
LAGS_S = [0.02, 0.05, 0.1, 0.2, 0.4]


def pooled_r2(z, estimate):
    """1 - sum of squared errors / total sum of squares, over all dimensions at once."""
    return 1.0 - ((z - estimate) ** 2).sum() / ((z - z.mean(axis=0)) ** 2).sum()


def lagged(z, steps):
    """z delayed by `steps` rows, the first rows holding z[0]."""
    return np.vstack([np.repeat(z[:1], steps, axis=0), z[:-steps]])


# The groups of the environment vector's columns (`sama_log.ENV_COLUMNS`).
MASS, OTHER_MODEL = [0], list(range(1, 7))
FORCE, TORQUE = list(range(7, 10)), list(range(10, 13))
# (label, [(entries, lag in s or None for the training midpoint), ...]); the entries not named
# are on time
GROUP_ORACLES = [
    ("wrench on time, model 0.1s", [(MASS + OTHER_MODEL, 0.1)]),
    ("wrench on time, model 0.2s", [(MASS + OTHER_MODEL, 0.2)]),
    ("wrench on time, model 0.4s", [(MASS + OTHER_MODEL, 0.4)]),
    ("wrench on time, model mid", [(MASS + OTHER_MODEL, None)]),
    ("wrench on time, mass, rest mid", [(OTHER_MODEL, None)]),
    ("wrench on time, mass 0.1s, rest mid", [(MASS, 0.1), (OTHER_MODEL, None)]),
    ("torque 0.1s", [(TORQUE, 0.1)]),
    ("torque 0.4s", [(TORQUE, 0.4)]),
    ("force 0.1s", [(FORCE, 0.1)]),
    ("torque 0.4s, model 0.2s", [(TORQUE, 0.4), (MASS + OTHER_MODEL, 0.2)]),
]


def load(path):
    z, zhat, e = read_latents(path)
    return np.array(z), np.array(zhat), np.array(e)


def encoder(run_dir):
    """z of the run from e (`SamaPolicy.encode`: mu(e), or with the mass and the force in it
    for `latent = mass-force`), and e's training midpoint."""
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    import torch
    from load_policy import SamaPolicy

    policy = SamaPolicy(f"{run_dir}/weights.safetensors")
    if policy.mu is None:
        sys.exit(f"{run_dir}: the policy has no encoder mu (an `sa` run)")

    def mu(e):
        with torch.no_grad():
            e = torch.as_tensor(e, dtype=torch.float32)
            return policy.encode(e).double().numpy()

    return mu, policy.env_mean.double().numpy()


def main(paths, run_dir=None):
    mu, midpoint = encoder(run_dir) if run_dir else (None, None)
    labels = [f"z(t-{d:g}s)" for d in LAGS_S]
    if mu:
        labels += [label for label, _ in GROUP_ORACLES]
    print("R² of: phi |", " | ".join(labels))
    table = []
    for path in paths:
        z, zhat, e = load(path)
        row = [pooled_r2(z, zhat)] + [
            pooled_r2(z, lagged(z, int(round(d / DT_S)))) for d in LAGS_S
        ]
        for _, groups in GROUP_ORACLES if mu else []:
            late = e.copy()
            for entries, d in groups:
                late[:, entries] = (
                    midpoint[entries] if d is None
                    else lagged(e, int(round(d / DT_S)))[:, entries]
                )
            row.append(pooled_r2(z, mu(late)))
        table.append(row)
        print(path, " ".join(f"{v:7.3f}" for v in row))
    print("mean: ", " ".join(f"{v:7.3f}" for v in np.mean(table, axis=0)))


if __name__ == "__main__":
    args = sys.argv[1:]
    run = None
    if args[:1] == ["--run"] and len(args) >= 2:
        run, args = args[1], args[2:]
    if not args:
        sys.exit(__doc__)
    main(args, run)
