"""Reading `sama simulate --controller sama ... --out LOG.csv` logs, shared by the tools.

A log has one row per 2 ms step, with z1..zK (z from the true e), zhat1..zhatK (phi's estimate)
and the 13 entries of e (docs/simulator.md). Needs: Python 3 alone.
"""
import csv
import sys

# The environment vector's columns in a log, in `sama_sim::EnvParams::NAMES` order.
ENV_COLUMNS = ["mass", "jx", "jy", "jz", "cdv", "cdw", "arm",
               "fext_x", "fext_y", "fext_z", "text_x", "text_y", "text_z"]


def read_latents(path):
    """(z, zhat, e) of the log at `path`, each a list of rows (one per step) of floats; exits
    with a message naming the file if the log has no rows, no z1/zhat1 or an e column missing."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"{path}: no rows")
    k = 0
    while f"z{k + 1}" in rows[0] and f"zhat{k + 1}" in rows[0]:
        k += 1
    if k == 0:
        sys.exit(f"{path}: no z1/zhat1 columns (a `sama simulate --controller sama` log has them)")
    missing = [c for c in ENV_COLUMNS if c not in rows[0]]
    if missing:
        sys.exit(f"{path}: no column {missing[0]}")
    z = [[float(r[f"z{d + 1}"]) for d in range(k)] for r in rows]
    zhat = [[float(r[f"zhat{d + 1}"]) for d in range(k)] for r in rows]
    e = [[float(r[c]) for c in ENV_COLUMNS] for r in rows]
    return z, zhat, e
