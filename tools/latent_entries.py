"""Which entries of z hold phi's R² down: the R² of ẑ entry by entry, over many flights.

    python tools/latent_entries.py LOG.csv [LOG.csv ...]

Each LOG.csv is a `sama simulate --controller sama --run RUN ... --out LOG.csv` log (columns
z1..zK = the z the policy would fly with from the true e, zhat1..zhatK = phi's estimate, and the
13 entries of e). `sama eval` reports, per episode, the pooled R² 1 − Σ_d SS_res,d / Σ_d SS_tot,d
(sums over the steps and the K entries) and its mean over episodes; the tool prints that mean
first, so that it can be checked against `sama eval`'s figure for the same seeds.

Then, for each entry d, with SS summed over all logs (each log's SS_tot about its own mean, as
in the pooled R²):

    R²             1 − SS_res,d / SS_tot,d
    share of tot   SS_tot,d / Σ SS_tot: its weight in the pooled R²
    share of res   SS_res,d / Σ SS_res: its part of what the pooled R² misses
    follows        the two entries of e whose value it is most correlated with (|Pearson r| over
                   every 100th step of all logs)

An entry with a large share of the residual and an R² below 0 is one that phi does not follow:
the pooled R² rises most by estimating it better (or by a latent in which it varies less).

Example (30 realizations, as `sama eval --episodes 30`):

    for k in $(seq 0 29); do
      sama simulate --controller sama --run RUN --scenario wind --seed $k --out /tmp/w-$k.csv
    done
    python tools/latent_entries.py /tmp/w-*.csv

Needs: Python 3 alone.
"""
import math
import sys

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from sama_log import ENV_COLUMNS, read_latents  # noqa: E402


def read(path):
    """z, ẑ and e of one log, entry by entry (columns)."""
    z, zh, e = read_latents(path)
    return [list(c) for c in zip(*z)], [list(c) for c in zip(*zh)], [list(c) for c in zip(*e)]


def pearson(a, b):
    ma, mb = sum(a) / len(a), sum(b) / len(b)
    cov = sum((x - ma) * (y - mb) for x, y in zip(a, b))
    va = sum((x - ma) ** 2 for x in a)
    vb = sum((y - mb) ** 2 for y in b)
    return cov / math.sqrt(va * vb) if va > 0 and vb > 0 else 0.0


def main():
    paths = sys.argv[1:]
    if not paths or paths[0] in ("-h", "--help"):
        sys.exit(__doc__)
    k = None
    res = tot = None
    pooled = []
    z_sub, e_sub = None, None
    for path in paths:
        z, zh, e = read(path)
        if k is None:
            k = len(z)
            res, tot = [0.0] * k, [0.0] * k
            z_sub, e_sub = [[] for _ in range(k)], [[] for _ in ENV_COLUMNS]
        elif len(z) != k:
            sys.exit(f"{path}: {len(z)} entries of z, the first log has {k}")
        sr = st = 0.0
        for d in range(k):
            m = sum(z[d]) / len(z[d])
            t = sum((v - m) ** 2 for v in z[d])
            r = sum((v - h) ** 2 for v, h in zip(z[d], zh[d]))
            res[d] += r
            tot[d] += t
            sr += r
            st += t
            z_sub[d] += z[d][::100]
        for i in range(len(ENV_COLUMNS)):
            e_sub[i] += e[i][::100]
        if st > 0:
            pooled.append(1.0 - sr / st)
    print(f"{len(paths)} logs; mean over logs of the pooled R² of ẑ: "
          + (f"{sum(pooled) / len(pooled):.3f}" if pooled else "— (z does not vary)"))
    rs, ts = sum(res), sum(tot)
    for d in range(k):
        r2 = f"{1.0 - res[d] / tot[d]:+.3f}" if tot[d] > 0 else "  —   "
        corr = sorted(((abs(pearson(e_sub[i], z_sub[d])), n) for i, n in enumerate(ENV_COLUMNS)),
                      reverse=True)
        print(f"z{d + 1}: R² {r2}, share of tot {tot[d] / ts if ts else 0:.2f}, "
              f"share of res {res[d] / rs if rs else 0:.2f}; follows {corr[0][1]} "
              f"(|r| {corr[0][0]:.2f}), {corr[1][1]} ({corr[1][0]:.2f})")


if __name__ == "__main__":
    main()
