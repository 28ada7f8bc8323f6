#!/usr/bin/env python3
"""stable-baselines3 PPO on a Python port of dmfb's routing environment, with the paper's Table 1
network and settings, so that `dmfb train` and stable-baselines3 learn the same problem.

The port (written for dmfb from src/rl/env.rs and src/sim/tasks.rs, not from any other project):
a 3xHxW float observation (droplet, destination, blocked); actions N, S, E, W; +1.0 on arrival,
else +0.5 closer / -0.3 same / -0.8 farther by breadth-first distance around blocked cells; an
episode ends on arrival or after 2(H+W) steps, and both ends are terminal (dmfb's PPO does not
bootstrap at the cap; pass --bootstrap-cap for stable-baselines' time-limit handling); per
episode a random task: up to one 2x2/3x3 module per 25 electrodes (at most 20% of the chip,
none with --no-modules), a random free start and a reachable free destination.

usage:
  python3 scripts/sb3_reference.py --size 10 --steps 250000 --seed 1 --csv sb3-10.csv
  python3 scripts/sb3_reference.py --size 30 --steps 4096 --eval-every 0      # throughput only

Prints one line per evaluation (steps, wall seconds, greedy success, path ratio) and, at the
end, env steps per second of the whole run. Needs: pip install stable-baselines3 (torch,
gymnasium).
"""
import argparse
import csv
import sys
import time
from collections import deque

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv

MOVES = [(-1, 0), (1, 0), (0, 1), (0, -1)]  # N, S, E, W (dmfb's Dir::ALL)
UNREACHABLE = 1 << 30


def bfs(blocked: np.ndarray, goal) -> np.ndarray:
    """Steps from every cell to `goal` around `blocked` cells."""
    h, w = blocked.shape
    dist = np.full((h, w), UNREACHABLE, dtype=np.int64)
    dist[goal] = 0
    queue = deque([goal])
    while queue:
        r, c = queue.popleft()
        for dr, dc in MOVES:
            nr, nc = r + dr, c + dc
            if 0 <= nr < h and 0 <= nc < w and not blocked[nr, nc] and dist[nr, nc] == UNREACHABLE:
                dist[nr, nc] = dist[r, c] + 1
                queue.append((nr, nc))
    return dist


class Tasks:
    """dmfb's task distribution: modules, a free start, a reachable free destination."""

    def __init__(self, size: int, modules: bool, seed: int):
        self.size, self.modules, self.rng = size, modules, np.random.default_rng(seed)

    def draw_modules(self) -> np.ndarray:
        n = self.size
        blocked = np.zeros((n, n), dtype=bool)
        if not self.modules:
            return blocked
        budget = int(0.2 * n * n)
        wanted = int(self.rng.integers(0, max(n * n // 25, 1) + 1))
        placed, covered = 0, 0
        for _ in range(wanted * 4):
            if placed >= wanted:
                break
            side = 2 if self.rng.random() < 0.5 else 3
            if side > n or covered + side * side > budget:
                continue
            r, c = int(self.rng.integers(0, n - side + 1)), int(self.rng.integers(0, n - side + 1))
            if not blocked[r:r + side, c:c + side].any():
                blocked[r:r + side, c:c + side] = True
                covered += side * side
                placed += 1
        return blocked

    def next(self):
        while True:
            blocked = self.draw_modules()
            free = list(zip(*np.nonzero(~blocked)))
            if len(free) < 2:
                continue
            start = free[int(self.rng.integers(len(free)))]
            dist = bfs(blocked, start)
            reachable = [c for c in free if c != start and dist[c] != UNREACHABLE]
            if reachable:
                return blocked, start, reachable[int(self.rng.integers(len(reachable)))]


class RoutingPort(gym.Env):
    """One droplet, one task per episode (see the module docstring)."""

    def __init__(self, size: int, modules: bool, seed: int, bootstrap_cap: bool = False):
        super().__init__()
        self.size, self.cap, self.bootstrap_cap = size, 4 * size, bootstrap_cap
        self.tasks = Tasks(size, modules, seed)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (3, size, size), np.float32)
        self.action_space = gym.spaces.Discrete(4)

    def reset(self, *, seed=None, options=None):
        self.blocked, self.pos, self.dest = self.tasks.next()
        self.dist = bfs(self.blocked, self.dest)
        self.steps = 0
        self.obs = np.zeros((3, self.size, self.size), dtype=np.float32)
        self.obs[2][self.blocked] = 1.0
        self.obs[1][self.dest] = 1.0
        self.obs[0][self.pos] = 1.0
        return self.obs.copy(), {}

    def step(self, action):
        self.steps += 1
        before = self.dist[self.pos]
        dr, dc = MOVES[int(action) & 3]
        r, c = self.pos[0] + dr, self.pos[1] + dc
        if 0 <= r < self.size and 0 <= c < self.size and not self.blocked[r, c]:
            self.obs[0][self.pos] = 0.0
            self.pos = (r, c)
            self.obs[0][self.pos] = 1.0
        if self.pos == self.dest:
            return self.obs.copy(), 1.0, True, False, {"arrived": True}
        after = self.dist[self.pos]
        reward = 0.5 if after < before else (-0.3 if after == before else -0.8)
        capped = self.steps >= self.cap
        terminated = capped and not self.bootstrap_cap
        return self.obs.copy(), reward, terminated, capped and self.bootstrap_cap, {}


class Table1(BaseFeaturesExtractor):
    """The paper's Table 1 convolutions (3x3, padding 1, ReLU; 2x2 ceil-mode pools)."""

    def __init__(self, space: gym.spaces.Box):
        c, side, _ = space.shape
        for _ in range(3):
            side = (side + 1) // 2
        super().__init__(space, features_dim=128 * side * side)
        layers, cin = [], c
        for cout in (32, 64, 128):
            for _ in range(2):
                layers += [torch.nn.Conv2d(cin, cout, 3, padding=1), torch.nn.ReLU()]
                cin = cout
            layers.append(torch.nn.MaxPool2d(2, 2, ceil_mode=True))
        self.net = torch.nn.Sequential(*layers, torch.nn.Flatten())

    def forward(self, x):
        return self.net(x)


def evaluate(model: PPO, size: int, modules: bool, tasks: int, seed: int):
    """Greedy success share and mean (steps / shortest path) over successes, held-out tasks."""
    env = RoutingPort(size, modules, seed)
    ok, ratio = 0, 0.0
    for _ in range(tasks):
        obs, _ = env.reset()
        shortest = max(int(env.dist[env.pos]), 1)
        for steps in range(1, env.cap + 1):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            if info.get("arrived"):
                ok, ratio = ok + 1, ratio + steps / shortest
            if terminated or truncated:
                break
    return ok / tasks, (ratio / ok if ok else float("nan"))


class Curve(BaseCallback):
    """Greedy evaluation every `every` env steps, printed and written as CSV rows."""

    def __init__(self, args, writer):
        super().__init__()
        self.args, self.writer, self.next, self.start = args, writer, args.eval_every, time.perf_counter()

    def _on_step(self) -> bool:
        if self.args.eval_every and self.num_timesteps >= self.next:
            self.next += self.args.eval_every
            a = self.args
            success, path = evaluate(self.model, a.size, not a.no_modules, a.eval_tasks, 10_000 + a.seed)
            wall = time.perf_counter() - self.start
            print(f"{self.num_timesteps} steps, {wall:.1f} s: success {success:.3f}, path x{path:.4f}", flush=True)
            self.writer.writerow(["stable-baselines3", a.seed, self.num_timesteps, f"{wall:.2f}", success, path])
            if a.stop_at and success >= a.stop_at and path <= a.stop_path:
                return False
        return True


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--size", type=int, required=True)
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--eval-every", type=int, default=10_240)
    p.add_argument("--eval-tasks", type=int, default=200)
    p.add_argument("--stop-at", type=float, default=0.0, help="stop once greedy success reaches this")
    p.add_argument("--stop-path", type=float, default=1.01, help="... and the path ratio is at most this")
    p.add_argument("--no-modules", action="store_true")
    p.add_argument("--bootstrap-cap", action="store_true")
    p.add_argument("--csv", default="/dev/null")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    venv = DummyVecEnv([
        (lambda k=k: RoutingPort(a.size, not a.no_modules, 1000 * a.seed + k, a.bootstrap_cap)) for k in range(8)
    ])
    model = PPO(
        "CnnPolicy", venv, learning_rate=2.5e-4, n_steps=128, batch_size=256, n_epochs=4, gamma=0.99,
        gae_lambda=0.95, clip_range=0.2, ent_coef=0.01, vf_coef=0.5, max_grad_norm=0.5, seed=a.seed,
        policy_kwargs=dict(features_extractor_class=Table1, net_arch=dict(pi=[], vf=[]), normalize_images=False),
        device="cpu", verbose=0,
    )
    with open(a.csv, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["trainer", "seed", "steps", "wall_s", "success", "path_ratio"])
        start = time.perf_counter()
        model.learn(total_timesteps=a.steps, callback=Curve(a, writer))
        wall = time.perf_counter() - start
    print(f"stable-baselines3 {a.size}x{a.size}: {model.num_timesteps} env steps in {wall:.1f} s = "
          f"{model.num_timesteps / wall:.0f} steps/s (evaluations included)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
