#!/usr/bin/env python3
"""Time the authors' DMFB-Env (or a fork of it) beside `cargo bench --bench sim_steps`: random
actions, one process, steps per second, at 10x10 and 30x30, without modules and with one 2x2
module per 25 electrodes (as dmfb's tasks draw them).

usage: python3 scripts/bench_dmfb_env.py CHECKOUT [SECONDS]
  CHECKOUT holds dmfb_env/envs/dmfb.py (class DMFBEnv); needs numpy and gym 0.26.
  Pin it to the core the Rust bench runs on: taskset -c 1 python3 scripts/bench_dmfb_env.py ...
"""
import random
import sys
import time

sys.path.insert(0, sys.argv[1])
from dmfb_env.envs.dmfb import DMFBEnv  # noqa: E402

SECONDS = float(sys.argv[2]) if len(sys.argv) > 2 else 3.0


def steps_per_second(size: int, modules: int) -> float:
    random.seed(9)
    env = DMFBEnv(size, size, b_random=False, n_modules=modules)
    env.reset()
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < SECONDS:
        for _ in range(1000):
            _, _, done, _ = env.step(random.randrange(4))
            if done:
                env.reset()
        n += 1000
    return n / (time.perf_counter() - start)


for size in (10, 30):
    for modules in (0, size * size // 25):
        print(f"DMFB-Env {size}x{size}, {modules} modules: {steps_per_second(size, modules):,.0f} steps/s")
