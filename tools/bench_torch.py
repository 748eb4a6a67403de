"""PyTorch eager timings of sama's networks: the peer of `sama bench` (docs/benchmarks.md).

    python tools/bench_torch.py RUN_DIR [SA_RUN_DIR]

Times one action at batch 1, one thread, under torch.no_grad(), as the paper's controllers run
(paper Table III: PyTorch): sama-true-z = mu + pi, sama = phi over the full 400-step window +
pi (PyTorch has no incremental convolution), sa = pi alone. Prints the median, mean and p99 in
microseconds over 3000 calls after 300 warm-up calls. Needs: torch, safetensors.
"""
import statistics
import sys
import time

import torch

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from load_policy import SamaPolicy  # noqa: E402


def timed(fn, n=3000, warm=300):
    for _ in range(warm):
        fn()
    us = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        us.append(1e6 * (time.perf_counter() - t0))
    us.sort()
    return statistics.median(us), statistics.fmean(us), us[int(0.99 * (len(us) - 1))]


def main():
    torch.set_num_threads(1)
    p = SamaPolicy(f"{sys.argv[1]}/weights.safetensors")
    n_obs = p.obs_mean.shape[0]
    n_act = p.act_mean.shape[0]
    obs = torch.randn(1, n_obs)
    env = torch.randn(1, 13)
    x_hist = torch.randn(1, 400, 12)
    a_hist = torch.rand(1, 400, n_act) * 8
    rows = []
    with torch.no_grad():
        rows.append(("sama-true-z", timed(lambda: p(obs, env))))
        if p.phi is not None:
            def sama():
                z = p.estimate(x_hist, a_hist)
                o = (obs - p.obs_mean) / p.obs_std
                return p.act_mean + p.act_std * p.pi(torch.cat([o, z], dim=-1))
            rows.append(("sama", timed(sama)))
            rows.append(("phi alone", timed(lambda: p.estimate(x_hist, a_hist))))
        if len(sys.argv) > 2:
            sa = SamaPolicy(f"{sys.argv[2]}/weights.safetensors")
            rows.append(("sa", timed(lambda: sa(obs, env))))
    print(f"torch {torch.__version__}, 1 thread, eager, batch 1")
    for name, (med, mean, p99) in rows:
        print(f"{name:>12}: median {med:8.1f} us, mean {mean:8.1f} us, p99 {p99:8.1f} us")


if __name__ == "__main__":
    main()
