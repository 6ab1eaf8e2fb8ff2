"""A real client of the goal-conditioned Gymnasium face: Stable-Baselines3's DQN with its
HerReplayBuffer, unchanged, on gdqn_jax/AirHockeyGoal-v0, after Gymnasium's and SB3's env
checkers.

    pip install -e .[bench]      # stable-baselines3 and torch
    python experiments/sb3_her.py [--steps 20000] [--goals uniform]

The paper's reward prices a strike by its speed towards the target as well as by where it
crosses the line, so `compute_reward` reads the strike's impulse from the stored infos: SB3's
buffer passes them with copy_info_dict=True. Prints the steps trained, the wall time, and the
greedy policy's mean return and skill-goal rate over 20 episodes.
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import numpy as np

import gdqn_jax  # noqa: F401  (registers the envs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--goals", default="uniform")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3 import DQN, HerReplayBuffer
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make("gdqn_jax/AirHockeyGoal-v0", goals=args.goals)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=False)
    model = DQN("MultiInputPolicy", env, seed=args.seed, learning_starts=1000, verbose=0,
                replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future",
                                          copy_info_dict=True))
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    wall = time.perf_counter() - t0
    rets, wins = [], []
    for ep in range(20):
        obs, _ = env.reset(seed=10_000 + ep)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, te, tr, info = env.step(int(action))
            total += r
            done = te or tr
        rets.append(total)
        wins.append(bool(info.get("is_success", False)))
    print(f"SB3 DQN + HerReplayBuffer: {model.num_timesteps} steps in {wall:.1f} s; greedy over "
          f"20 episodes: return {np.mean(rets):.1f}, skill goals {np.mean(wins):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
