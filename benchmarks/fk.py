"""Forward kinematics speed: one `forward` call, and the batch path on 100k poses.

Goals (issue 2): under 50 microseconds for one `forward` call; at least 1,000,000 poses per
second for `forward_batch` (joint positions) on one core.
Run: python benchmarks/fk.py
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the goal says

import numpy as np  # noqa: E402

from handviz import HandModel  # noqa: E402
from handviz.model.parameters import LOWER, UPPER  # noqa: E402


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(LOWER), LOWER, -300.0)
    hi = np.where(np.isfinite(UPPER), UPPER, 300.0)
    return rng.uniform(lo, hi, size=(n, 21))


def best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    model = HandModel()
    one = random_poses(1)[0]
    single_calls = 20000
    t_first = time.perf_counter()
    model.forward(one)  # loads (or, the first time, compiles) the numba kernels
    t_first = time.perf_counter() - t_first
    t_single = best_of(lambda: [model.forward(one) for _ in range(single_calls)], 3) / single_calls
    mapping = dict(zip(model.parameter_names, one.tolist(), strict=True))
    t_mapping = best_of(lambda: [model.forward(mapping) for _ in range(single_calls)], 3)
    t_mapping /= single_calls

    batch = random_poses(100_000)
    model.forward_batch(batch[:1])
    t_batch = best_of(lambda: model.forward_batch(batch), 5)
    t_frames = best_of(lambda: model.frames_batch(batch), 3)
    rate = len(batch) / t_batch

    us = t_single * 1e6
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"forward (21-array)      {us:8.1f} us   goal < 50 us    ratio {us / 50:.2f}")
    print(f"forward (name mapping)  {t_mapping * 1e6:8.1f} us")
    print(
        f"forward_batch 100k      {t_batch * 1e3:8.1f} ms   {rate:,.0f} poses/s   "
        f"goal >= 1,000,000   ratio {rate / 1e6:.2f}"
    )
    print(
        f"first call              {t_first * 1e3:8.1f} ms (numba kernels: from cache, or compiled)"
    )
    frames_rate = len(batch) / t_frames
    print(
        f"frames_batch 100k       {t_frames * 1e3:8.1f} ms   {frames_rate:,.0f} poses/s (15 frames)"
    )


if __name__ == "__main__":
    main()
