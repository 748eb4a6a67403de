"""Paired comparison of two `sama eval --json` outputs over the same realizations.

    python3 tools/paired_ape.py A.json B.json [CONTROLLER]

A and B are `sama eval ... --json > FILE` of two runs (or two controllers) on the same
trajectory, scenario and episode count, so that episode k of each is realization k. For each
controller in both (or only CONTROLLER), prints the mean and median APE of each file, the paired
difference B - A (mean, its standard error over the episodes, and in how many episodes B is
lower). Two trainings of one method differ by about 0.004 m under heart + wind
(docs/learning.md, session 41): a paired difference within two standard errors of 0 says
little. Standard library only.
"""
import json
import statistics
import sys


def rows(path):
    with open(path) as f:
        doc = json.load(f)
    return doc, {r["controller"]: r for r in doc["results"]}


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    (da, a), (db, b) = rows(sys.argv[1]), rows(sys.argv[2])
    for key in ("trajectory", "scenario", "episodes"):
        if da[key] != db[key]:
            sys.exit(f"the files differ in `{key}`: {da[key]} against {db[key]}")
    names = [sys.argv[3]] if len(sys.argv) == 4 else [n for n in a if n in b]
    if not names or any(n not in a or n not in b for n in names):
        sys.exit("no controller in both files" if not names else f"`{names[0]}` is not in both")
    for n in names:
        ea, eb = a[n].get("episode_ape_m"), b[n].get("episode_ape_m")
        if ea is None or eb is None:
            sys.exit("a file without `episode_ape_m`: written by sama before session 47")
        if any(x is None for x in ea + eb):
            print(f"{n}: an episode APE is not finite; skipped")
            continue
        d = [y - x for x, y in zip(ea, eb)]
        se = statistics.pstdev(d) / max(len(d) - 1, 1) ** 0.5
        print(
            f"{n}: A {statistics.fmean(ea):.4f} m (median {statistics.median(ea):.4f}), "
            f"B {statistics.fmean(eb):.4f} m (median {statistics.median(eb):.4f}); "
            f"B - A {statistics.fmean(d):+.4f} ± {se:.4f} m (SE), "
            f"B lower in {sum(x < 0 for x in d)} of {len(d)}"
        )


if __name__ == "__main__":
    main()
