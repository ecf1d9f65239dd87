"""Inverse kinematics: how often random reachable targets are reached, and how fast.

Goals (issue 13): one finger's solve under 1 ms (median); five fingertips plus the palm (the
wrist) under 5 ms; at least 95 % of random reachable targets reached within 1 mm. A reachable
target is a joint of a random pose inside the ranges; the solve starts from another random pose
(for one finger: the same pose with that finger's three parameters from another). The "drag"
cases start near the answer (the target pose moved by a few degrees and millimetres), as a
viewer's handle does between two updates; "beyond reach" drags a fingertip past its reach.
Seeded. Times are wall clock per solve_ik call (CPU time beside them: on a loaded machine the
two differ).
Run: python benchmarks/ik.py [number of cases per kind, default 400]
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core

import numpy as np  # noqa: E402

from handviz import HandModel  # noqa: E402
from handviz.model.fingers import FINGER_TABLE, FINGERTIPS, JOINT_NAMES  # noqa: E402
from handviz.model.ik import solve_ik  # noqa: E402
from handviz.model.parameters import INDEX, LOWER, UPPER  # noqa: E402

GOAL_FINGER_MS, GOAL_HAND_MS, GOAL_SHARE = 1.0, 5.0, 0.95
J = {name: i for i, name in enumerate(JOINT_NAMES)}


def random_poses(n: int, rng: np.random.Generator, position_range: float = 300.0) -> np.ndarray:
    lo = np.where(np.isfinite(LOWER), LOWER, -position_range)
    hi = np.where(np.isfinite(UPPER), UPPER, position_range)
    return rng.uniform(lo, hi, size=(n, len(LOWER)))


def nudged(theta: np.ndarray, rng: np.random.Generator, scale: float = 3.0) -> np.ndarray:
    """A pose a few degrees and mm from ``theta``, inside the ranges."""
    return np.clip(theta + rng.normal(scale=scale, size=theta.shape), LOWER, UPPER)


def finger_cases(model, n, rng, kind, drag=False):
    poses, others = random_poses(n, rng), random_poses(n, rng)
    joints = model.forward_batch(poses)
    for k in range(n):
        finger = FINGER_TABLE[rng.integers(len(FINGER_TABLE))]
        names = finger.joint_names
        joint = names[-1] if kind == "tip" else names[rng.integers(1, len(names) - 1)]
        cols = [INDEX[p] for p in finger.parameters]
        start = poses[k].copy()
        start[cols] = nudged(poses[k], rng)[cols] if drag else others[k, cols]
        yield {joint: joints[k, J[joint]]}, start, {}


def beyond_reach_cases(model, n, rng):
    poses = random_poses(n, rng)
    joints = model.forward_batch(poses)
    for k in range(n):
        finger = FINGER_TABLE[rng.integers(len(FINGER_TABLE))]
        mcp, tip = joints[k, J[finger.joint_names[0]]], joints[k, J[finger.tip]]
        target = mcp + (tip - mcp) * rng.uniform(1.3, 3.0)  # past the tip, away from the MCP
        yield {finger.tip: target}, poses[k], {}


def hand_cases(model, n, rng, drag=False):
    poses, others = random_poses(n, rng), random_poses(n, rng)
    joints = model.forward_batch(poses)
    for k in range(n):
        targets = {name: joints[k, J[name]] for name in ("wrist", *FINGERTIPS)}
        start = nudged(poses[k], rng) if drag else others[k]
        yield targets, start, {"move_hand": True}


def run(model, cases):
    reach, solves_ok, wall, cpu, starts, iterations = [], [], [], [], [], []
    for targets, start, kwargs in cases:
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        result = solve_ik(model, targets, start, **kwargs)
        wall.append(time.perf_counter() - t_wall)
        cpu.append(time.process_time() - t_cpu)
        values = list(result.reach.values())
        reach += values
        solves_ok.append(max(values) < 1.0)
        starts.append(result.starts)
        iterations.append(result.iterations)
    wall, cpu = np.array(wall) * 1e3, np.array(cpu) * 1e3
    return {
        "share": float(np.mean(np.array(reach) < 1.0)),
        "solves": float(np.mean(solves_ok)),
        "median": float(np.median(wall)),
        "p95": float(np.percentile(wall, 95)),
        "cpu": float(np.median(cpu)),
        "cpu95": float(np.percentile(cpu, 95)),
        "starts": float(np.mean(starts)),
        "iterations": float(np.median(iterations)),
    }


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 400
    model = HandModel()
    t_first = time.perf_counter()
    solve_ik(model, {"I_tip": (30.0, 150.0, 30.0)}, "open hand")  # numba: cache or compile
    t_first = time.perf_counter() - t_first
    rng = np.random.default_rng(13)
    kinds = [
        ("one fingertip", finger_cases(model, n, rng, "tip"), GOAL_FINGER_MS, True),
        ("one PIP/DIP", finger_cases(model, n, rng, "pip or dip"), GOAL_FINGER_MS, True),
        ("5 tips + palm, move_hand", hand_cases(model, n, rng), GOAL_HAND_MS, True),
        (
            "drag: one fingertip",
            finger_cases(model, n, rng, "tip", drag=True),
            GOAL_FINGER_MS,
            True,
        ),
        ("drag: 5 tips + palm", hand_cases(model, n, rng, drag=True), GOAL_HAND_MS, True),
        ("drag: tip beyond reach", beyond_reach_cases(model, n, rng), GOAL_FINGER_MS, False),
    ]
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {n} cases per kind")
    print(f"first call {t_first * 1e3:.0f} ms (numba kernels: from cache, or compiled)")
    print(
        f"{'case':26s} {'<1 mm':>7s} {'ratio':>6s} {'solves':>7s} {'median':>8s} {'goal':>6s} "
        f"{'ratio':>6s} {'p95':>8s} {'cpu med':>8s} {'cpu p95':>8s} {'starts':>6s} {'iters':>5s}"
    )
    for name, cases, goal_ms, reachable in kinds:
        r = run(model, cases)
        share = (
            f"{r['share']:7.1%} {r['share'] / GOAL_SHARE:6.2f}"
            if reachable
            else f"{'-':>7s} {'':6s}"
        )
        solves = f"{r['solves']:7.1%}" if reachable else f"{'-':>7s}"
        print(
            f"{name:26s} {share} {solves} {r['median']:6.3f}ms {goal_ms:4.0f}ms "
            f"{r['median'] / goal_ms:6.2f} {r['p95']:6.3f}ms {r['cpu']:6.3f}ms {r['cpu95']:6.3f}ms "
            f"{r['starts']:6.2f} {r['iterations']:5.0f}"
        )
    print("<1 mm: share of targets within 1 mm (goal 95 %); solves: share with every target so;")
    print("ratios: share / 95 % (>= 1 meets it), median / goal (<= 1 meets it); starts: mean.")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
