"""Gymnasium examples: pycma's ask/tell through ``throwing/Throw-v0`` solving the paper's
situation l1, then random actions through the batched vector environment.

    python examples/gymnasium_envs.py [--seed 0] [--max-updates 200] [--num-envs 1024]

Exit status 0 when the search solved l1, 1 otherwise.
"""

import argparse
import sys
import time

import cma
import gymnasium as gym
import numpy as np

import throwing.envs  # noqa: F401 (registers throwing/Throw-v0 and throwing/ThrowLatent-v0)


def solve_l1(seed=0, max_updates=200, target=1.0):
    """CMA-ES over the 33-D action of Throw-v0, one episode per candidate. The fitness is the
    objective (-reward) plus info["validity"], as `throwing search --space action` ranks them."""
    env = gym.make("throwing/Throw-v0")
    es = cma.CMAEvolutionStrategy(np.zeros(33), 0.4, {"popsize": 64, "seed": seed + 1, "bounds": [-1, 1],
                                                       "verbose": -9})
    for update in range(1, max_updates + 1):
        xs = es.ask()
        fitness = []
        for x in xs:
            env.reset(seed=seed, options={"situation": "l1", "target": target})
            _, reward, _, _, info = env.step(np.asarray(x, dtype=np.float32))
            fitness.append(-reward + info["validity"])
            if info["solved"]:
                print(f"l1 solved after {update} updates: landing {info['landing_x']:.3f} m, "
                      f"objective {info['objective']:g}, valid throw {info['valid']}")
                return x, info
        es.tell(xs, fitness)
    print(f"l1 not solved in {max_updates} updates (best fitness {min(fitness):.4g})")
    return None, None


def random_vector(num_envs=1024, steps=5, seed=0):
    """Random actions through the vector env: N throws in one batched backend call per step."""
    envs = gym.make_vec("throwing/Throw-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
    envs.reset(seed=seed)
    envs.action_space.seed(seed)
    t0 = time.perf_counter()
    released = valid = 0
    for _ in range(steps):
        _, rewards, terminated, _, infos = envs.step(envs.action_space.sample())
        final = infos["final_info"]  # SAME_STEP autoreset: the thrown episodes' info
        released += int(final["released"].sum())
        valid += int(final["valid"].sum())
    dt = time.perf_counter() - t0
    print(f"{steps} steps x {num_envs} envs of random actions: {released} released, {valid} valid "
          f"throws, mean reward {rewards.mean():.1f}, {steps * num_envs / dt:,.0f} env steps/s")
    envs.close()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-updates", type=int, default=200)
    ap.add_argument("--num-envs", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=5)
    a = ap.parse_args(argv)
    x, _ = solve_l1(a.seed, a.max_updates)
    random_vector(a.num_envs, a.steps, a.seed)
    return 0 if x is not None else 1


if __name__ == "__main__":
    sys.exit(main())
