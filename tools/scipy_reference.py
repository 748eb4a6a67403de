#!/usr/bin/env python3
"""Reference data for sama-control's discretization and LQR, from scipy.

Writes testdata/scipy_reference.json: for a few parameter vectors e and sampling times, the
continuous hover model (A_c, B_c) stated here independently of the Rust code, its zero-order-hold
discretization by scipy.linalg.expm of the augmented matrix, the DARE solution P by
scipy.linalg.solve_discrete_are and the gain K = -(R + B'PB)^-1 B'PA.

    python3 tools/scipy_reference.py   # needs numpy and scipy
"""
import json
import pathlib

import numpy as np
import scipy
import scipy.linalg as sla

G = 9.81
NAMES = ["mass", "jx", "jy", "jz", "cdv", "cdw", "arm",
         "fext_x", "fext_y", "fext_z", "text_x", "text_y", "text_z"]


def hover_model(e):
    """ẋ = A x + B u at hover, x = (p, v, roll, pitch, yaw, w), u = (df, tau)."""
    A = np.zeros((12, 12))
    B = np.zeros((12, 4))
    A[0:3, 3:6] = np.eye(3)
    A[3:6, 3:6] = -e["cdv"] / e["mass"] * np.eye(3)
    A[3, 7] = G
    A[4, 6] = -G
    A[6:9, 9:12] = np.eye(3)
    J = np.array([e["jx"], e["jy"], e["jz"]])
    A[9:12, 9:12] = np.diag(-e["cdw"] / J)
    B[5, 0] = 1.0 / e["mass"]
    B[9:12, 1:4] = np.diag(1.0 / J)
    return A, B


def zoh(A, B, dt):
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * dt
    M[:n, n:] = B * dt
    E = sla.expm(M)
    return E[:n, :n], E[:n, n:]


def main():
    nominal = dict(zip(NAMES, [1.3, 8.2e-3, 8.2e-3, 1.25e-2, 0.1, 1e-4, 0.165] + [0.0] * 6))
    low = dict(zip(NAMES, [1.0, 6.6e-3, 6.6e-3, 1.0e-2, 0.08, 8e-5, 0.13] + [0.0] * 6))
    heavy = dict(nominal, mass=2.6, arm=0.33, cdv=1.0, cdw=1e-3, text_x=2.0)
    weights = [
        ("lqr_default", [1000.0] * 3 + [10.0] * 3 + [1.0] * 3 + [0.1] * 3, [1.0] * 4),
        ("tube", [100.0] * 3 + [10.0] * 3 + [1.0] * 3 + [0.1] * 3, [1.0, 100.0, 100.0, 100.0]),
    ]
    cases = []
    for ename, e in [("nominal", nominal), ("train_low", low), ("model_error", heavy)]:
        Ac, Bc = hover_model(e)
        for dt in [0.002, 0.04]:
            Ad, Bd = zoh(Ac, Bc, dt)
            for wname, q, r in weights:
                Q, R = np.diag(q), np.diag(r)
                P = sla.solve_discrete_are(Ad, Bd, Q, R)
                K = -np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
                cases.append({
                    "name": f"{ename}/dt={dt}/{wname}",
                    "params": e, "dt": dt,
                    "A_c": Ac.tolist(), "B_c": Bc.tolist(),
                    "A_d": Ad.tolist(), "B_d": Bd.tolist(),
                    "Q_diag": q, "R_diag": r,
                    "P": P.tolist(), "K": K.tolist(),
                })
    out = {
        "generator": "tools/scipy_reference.py",
        "scipy": scipy.__version__,
        "numpy": np.__version__,
        "cases": cases,
    }
    path = pathlib.Path(__file__).resolve().parent.parent / "testdata" / "scipy_reference.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path} ({len(cases)} cases, scipy {scipy.__version__}, numpy {np.__version__})")


if __name__ == "__main__":
    main()
