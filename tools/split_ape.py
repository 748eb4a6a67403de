"""The position error of flights split at a plane: where a scenario's region acts, and where not.

    python tools/split_ape.py [--normal NX NY NZ] [--offset M] [--from S] LOG.csv [LOG.csv ...]

Each LOG.csv is a `sama simulate ... --out LOG.csv` log (columns t, px, py, pz, ref_px, ref_py,
ref_pz). The steps from `--from` seconds on (default 1.0: after the hover at the start) are
split into those inside the half-space { p : normal . p <= offset } (default normal (1, 0, 0),
offset 0 m: the windy half of `configs/scenarios/wind.toml` and the model-error half of
`model-error.toml`) and those outside it. For each half it prints, over all the logs' steps
there, the APE (the mean of |p - p_ref|) and the signed mean error p - p_ref per axis, which
shows a bias (a vehicle pushed downwind) that the APE alone does not. Then, for the steps
inside, the signed mean error by the time since the vehicle last entered the half-space (spans
0-0.1, 0.1-0.2, 0.2-0.4, 0.4-0.8, 0.8-1.6, 1.6-3.2 s): a lag after the entry fades, a steady
error does not.

Example (one controller, 30 realizations):

    for k in $(seq 0 29); do
      sama simulate --controller sama --run RUN --scenario wind --seed $k --out /tmp/w-$k.csv
    done
    python tools/split_ape.py /tmp/w-*.csv

Needs: Python 3 alone.
"""
import argparse
import csv
import math
import sys


SPANS_S = [0.0, 0.1, 0.2, 0.4, 0.8, 1.6, 3.2]


def split(paths, normal, offset, t_from):
    """Per half ("inside", "outside") and per span since the entry (`SPANS_S`, inside only):
    [steps, sum |e|, sum e_x, sum e_y, sum e_z]."""
    acc = {"inside": [0, 0.0, 0.0, 0.0, 0.0], "outside": [0, 0.0, 0.0, 0.0, 0.0]}
    spans = [[0, 0.0, 0.0, 0.0, 0.0] for _ in SPANS_S[1:]]
    for path in paths:
        try:
            add_log(path, normal, offset, t_from, acc, spans)
        except (KeyError, ValueError) as err:
            raise ValueError(f"{path}: {err!r} (a `sama simulate --out` log has t, px..pz, "
                             "ref_px..ref_pz as numbers)") from err
    return acc, spans


def add_log(path, normal, offset, t_from, acc, spans):
    """Adds the steps of one log to `acc` and `spans` (see `split`)."""
    entered = None  # when the vehicle last entered the half-space
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            t = float(row["t"])
            p = [float(row[k]) for k in ("px", "py", "pz")]
            side = sum(n * x for n, x in zip(normal, p)) <= offset
            if not side:
                entered = None
            elif entered is None:
                entered = t
            if t < t_from:
                    continue
            r = [float(row[k]) for k in ("ref_px", "ref_py", "ref_pz")]
            e = [a - b for a, b in zip(p, r)]
            targets = [acc["inside" if side else "outside"]]
            if side:
                k = next((i for i, hi in enumerate(SPANS_S[1:]) if t - entered < hi), None)
                if k is not None:
                    targets.append(spans[k])
            for a in targets:
                a[0] += 1
                a[1] += math.sqrt(sum(x * x for x in e))
                for i in range(3):
                    a[2 + i] += e[i]


def line(a):
    n, ape, ex, ey, ez = a
    if n == 0:
        return "no steps"
    return (f"{n} steps, APE {ape / n:.4f} m, mean error "
            f"x {100 * ex / n:+.2f} y {100 * ey / n:+.2f} z {100 * ez / n:+.2f} cm")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="+", help="sama simulate --out logs (CSV)")
    ap.add_argument("--normal", nargs=3, type=float, default=[1.0, 0.0, 0.0])
    ap.add_argument("--offset", type=float, default=0.0, help="m")
    ap.add_argument("--from", dest="t_from", type=float, default=1.0, help="s")
    args = ap.parse_args()
    try:
        acc, spans = split(args.logs, args.normal, args.offset, args.t_from)
    except (OSError, ValueError) as err:
        sys.exit(f"split_ape: {err}")
    print(f"{len(args.logs)} logs, steps from t = {args.t_from} s, "
          f"half-space normal {args.normal} . p <= {args.offset} m")
    for name, a in acc.items():
        print(f"{name:8s}: {line(a)}")
    print("inside, by the time since the entry:")
    for lo, hi, a in zip(SPANS_S, SPANS_S[1:], spans):
        print(f"  {lo:.1f}-{hi:.1f} s: {line(a)}")


if __name__ == "__main__":
    main()
