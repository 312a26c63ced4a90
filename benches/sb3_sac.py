"""Peer benchmark: Stable-Baselines3 SAC gradient-step throughput on CPU.

Times SB3's `SAC.train(gradient_steps=N, batch_size=256)` with the same sizes as StimLoop's
Rust (tch/libtorch) SAC (`stimloop bench learner`, which passes its own sizes): observation 26,
1 action, actor and twin critics with two hidden layers of 64 (`--width`; ReLU, SB3's default),
batch 256, Adam lr 1e-3, gamma 0.95, tau 0.005, automatic entropy tuning. The environment is a
dummy: only gradient steps on a replay buffer filled with random transitions are timed.

One SB3 gradient step = one replay sample + one entropy-coefficient update + one critic update
(twin critics) + one actor update + one Polyak target update (target_update_interval=1), the
same work as one `Sac::update` in src/control/rl/sac.rs.

Usage (with the tools venv, see tests/reference/requirements.txt):
    ~/.cache/stimloop/tools-venv/bin/python benches/sb3_sac.py [--steps 500] [--threads N]
        [--observation 26] [--actions 1] [--width 64] [--seed 0]
For a fair number on a shared 2-core machine, pin it: `taskset -c 1 python benches/sb3_sac.py`.
Prints one JSON line.
"""

import argparse
import json
import os
import time

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure
from stable_baselines3.common.utils import set_random_seed

BATCH_SIZE = 256
BUFFER_TRANSITIONS = 20_000
WARMUP_STEPS = 20


class DummyEnv(gym.Env):
    """Random observations in -5..5; the content does not matter for timing."""

    def __init__(self, observation: int, actions: int):
        super().__init__()
        self.observation_space = spaces.Box(-5.0, 5.0, shape=(observation,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(actions,), dtype=np.float32)

    def _obs(self):
        return self.np_random.uniform(-5.0, 5.0, self.observation_space.shape).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._obs(), {}

    def step(self, action):
        return self._obs(), -float(self.np_random.random()), False, False, {}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500, help="timed gradient steps")
    parser.add_argument(
        "--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)"
    )
    parser.add_argument("--observation", type=int, default=26)
    parser.add_argument("--actions", type=int, default=1)
    parser.add_argument("--width", type=int, default=64, help="units in each of the two hidden layers")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    set_random_seed(args.seed)

    env = DummyEnv(args.observation, args.actions)
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=BUFFER_TRANSITIONS,
        learning_starts=0,
        batch_size=BATCH_SIZE,
        tau=0.005,
        gamma=0.95,
        ent_coef="auto",
        target_update_interval=1,
        policy_kwargs=dict(net_arch=dict(pi=[args.width] * 2, qf=[args.width] * 2)),
        device="cpu",
        seed=args.seed,
        verbose=0,
    )
    # train() records losses to the logger; learn() would set it up, here we do it by hand.
    model.set_logger(configure(None, []))

    rng = np.random.default_rng(args.seed)
    buffer = model.replay_buffer
    for _ in range(BUFFER_TRANSITIONS):
        obs = rng.uniform(-5, 5, (1, args.observation)).astype(np.float32)
        next_obs = rng.uniform(-5, 5, (1, args.observation)).astype(np.float32)
        action = rng.uniform(-1, 1, (1, args.actions)).astype(np.float32)
        reward = -rng.random(1).astype(np.float32)
        buffer.add(obs, next_obs, action, reward, np.zeros(1, dtype=bool), [{}])

    model.train(gradient_steps=WARMUP_STEPS, batch_size=BATCH_SIZE)
    start = time.perf_counter()
    model.train(gradient_steps=args.steps, batch_size=BATCH_SIZE)
    seconds = time.perf_counter() - start

    print(
        json.dumps(
            {
                "engine": "stable-baselines3",
                "sb3_version": stable_baselines3.__version__,
                "torch_version": torch.__version__,
                "torch_threads": torch.get_num_threads(),
                "batch_size": BATCH_SIZE,
                "net_arch": [args.width] * 2,
                "observation": args.observation,
                "actions": args.actions,
                "steps": args.steps,
                "seconds": round(seconds, 4),
                "loadavg_1min": round(os.getloadavg()[0], 2),
                "gradient_steps_per_s": round(args.steps / seconds, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
