"""SAC gradient updates per second: this SAC, Stable-Baselines3's, populations, and the floor.

Identical settings for all (obs 111 / act 8 as Custom-Ant, (64, 64) ReLU, batch 256, CPU,
replay buffer pre-filled with random transitions, only ``update`` timed):

- this SAC, one learner and populations of 4 and 8 (learner-updates/s), with torch ops
  ("eager") and with ``SACConfig(compile=True)`` ("compiled": on a CPU the C++ kernel
  ``transfer/sac_native.cpp``), at 1 and 2 torch threads (the summary takes the best of each);
- Stable-Baselines3 SAC (``model.train``), at 1 and 2 threads;
- the machine's matrix-product rate (a large float32 matmul; the best of seven samples spread
  over the run, since the load of a shared machine varies) and the arithmetic floor of one
  update it implies (the products the update needs, ``update_flops``, at that rate); the
  distance to it is given for the fastest configuration and for each thread count. The fastest
  single learner is taken at two threads only if it is at least 5% faster there than at one:
  a second core that adds less would not be used, and it halves the floor, so run-to-run noise
  alone would otherwise decide which floor is reported.

Run: ``python bench/sac.py [--seconds S]``. The last line is one JSON object.
Stable-Baselines3 is a bench-only dependency (``pip install -e ".[bench]"``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import time

import numpy as np
import torch

OBS, ACT, HIDDEN, BATCH = 111, 8, (64, 64), 256


def rate(fn, seconds: float, warmup: int = 20) -> float:
    for _ in range(warmup):
        fn()
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        fn()
        count += 1
    return count / elapsed


def ours(members: int, seconds: float, compile: bool = False) -> float:
    from transfer.rl.sac import SAC, SACConfig

    agent = SAC(
        "custom_ant",
        list(range(members)),
        SACConfig(hidden=HIDDEN, batch_size=BATCH, buffer_size=20_000, compile=compile),
    )
    rng = np.random.default_rng(0)
    buf = agent.buffer
    buf.observations[:] = rng.standard_normal(buf.observations.shape)
    buf.next_observations[:] = rng.standard_normal(buf.next_observations.shape)
    buf.actions[:] = rng.uniform(-1, 1, buf.actions.shape)
    buf.rewards[:] = rng.standard_normal(buf.rewards.shape)
    buf.size = buf.capacity
    return members * rate(agent.update, seconds)


def stable_baselines3(seconds: float) -> float:
    import gymnasium as gym
    from stable_baselines3 import SAC as SB3SAC
    from stable_baselines3.common.logger import configure

    class Spaces(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS,), np.float32)
        action_space = gym.spaces.Box(-1, 1, (ACT,), np.float32)

    model = SB3SAC(
        "MlpPolicy",
        Spaces(),
        batch_size=BATCH,
        buffer_size=20_000,
        learning_starts=0,
        policy_kwargs={"net_arch": list(HIDDEN)},
        device="cpu",
        seed=0,
    )
    model.set_logger(configure(None, []))
    rng = np.random.default_rng(0)
    for _ in range(5_000):
        model.replay_buffer.add(
            rng.standard_normal((1, OBS)),
            rng.standard_normal((1, OBS)),
            rng.uniform(-1, 1, (1, ACT)),
            rng.standard_normal(1),
            np.zeros(1),
            [{}],
        )
    return rate(lambda: model.train(gradient_steps=1, batch_size=BATCH), seconds)


def matmul_gflops(seconds: float, size: int = 1024) -> float:
    a, b = torch.randn(size, size), torch.randn(size, size)
    return rate(lambda: a @ b, seconds, warmup=3) * 2 * size**3 / 1e9


def update_flops() -> float:
    """Floating-point operations of the products one SAC update needs (multiply-adds x 2).

    Counted as ``transfer.rl.sac`` computes the update, with nothing it can skip: the observation
    rows of the actor's and both critics' first layers are one product with s (shared by the
    critics' (s, a) and (s, a~) passes) and one with s' (actor and target critics); the actor
    runs over [s'; s], the critics over [(s, a); (s, a~)], the target critics over (s', a').
    Backward: parameter gradients from the rows that train ((s, a) for the critics, s for the
    actor), input gradients down to the first layer, and to a~ through the critics' action rows;
    no gradient of the observation inputs. Elementwise work is not counted.
    """
    h = HIDDEN[0]

    def macs(sizes):
        return sum(a * b for a, b in itertools.pairwise(sizes))

    actor_rest, critic_rest = macs((*HIDDEN, 2 * ACT)), macs((*HIDDEN, 1))  # after layer 0
    # Per sampled transition. First layers' observation rows: s @ [actor | critic 1 | critic 2]
    # and s' @ [actor | target 1 | target 2]; both critics' action rows: ACT x 2h.
    first_rows, action_rows = 2 * OBS * 3 * h, ACT * 2 * h
    actor = 2 * actor_rest  # actor after its first layer, over [s'; s]
    target = action_rows + 2 * critic_rest  # target critics on (s', a')
    critics = 2 * (action_rows + 2 * critic_rest)  # critics on (s, a) and (s, a~)
    forward = first_rows + actor + target + critics
    critics_back = 2 * critic_rest + 2 * 2 * critic_rest  # parameters from (s, a); inputs of both
    action_back = 2 * action_rows  # action rows' parameters from (s, a); the gradient to a~
    actor_back = 2 * actor_rest  # actor on s: parameters and input gradients
    backward = critics_back + action_back + actor_back + OBS * 3 * h  # + observation rows
    return 2.0 * BATCH * (forward + backward)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="timing window per measurement")
    args = parser.parse_args()
    s = args.seconds
    torch.set_flush_denormal(True)  # as SAC sets it, for every contender alike
    results: dict[str, float] = {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        # The machine's matrix-product rate: the best of samples spread over the run.
        rates = [matmul_gflops(s / 8)]
        results[f"sb3_{threads}t"] = stable_baselines3(s)
        for variant, compile in (("eager", False), ("compiled", True)):
            for members in (1, 4, 8):
                rates.append(matmul_gflops(s / 8))
                results[f"{variant}_{members}_{threads}t"] = ours(members, s, compile)
            print(
                f"{threads} thread(s), {variant}: ours {results[f'{variant}_1_{threads}t']:.0f} updates/s, "
                f"population 4 {results[f'{variant}_4_{threads}t']:.0f} and 8 {results[f'{variant}_8_{threads}t']:.0f} "
                f"learner-updates/s; SB3 {results[f'sb3_{threads}t']:.0f}",
                flush=True,
            )
        results[f"matmul_gflops_{threads}t"] = max(rates)
        print(
            f"{threads} thread(s): matmul {max(rates):.1f} GFLOP/s (samples {min(rates):.0f}-{max(rates):.0f})"
        )

    def best(members: int) -> tuple[float, str]:
        keys = [f"{v}_{members}_{t}t" for v in ("eager", "compiled") for t in (1, 2)]
        key = max(keys, key=results.__getitem__)
        return results[key], key

    def best_at(threads: int) -> float:  # fastest single learner at this thread count
        return max(results[f"{v}_1_{threads}t"] for v in ("eager", "compiled"))

    def floor_at(threads: int) -> float:
        return results[f"matmul_gflops_{threads}t"] * 1e9 / flops

    flops = update_flops()
    single, single_key = best(1)
    if single_key.endswith("_2t") and single < 1.05 * best_at(1):
        single_key = max((f"{v}_1_1t" for v in ("eager", "compiled")), key=results.__getitem__)
        single = results[single_key]
    population_8, population_8_key = best(8)
    sb3 = max(results["sb3_1t"], results["sb3_2t"])
    threads = int(single_key.split("_")[-1][0])
    floor = floor_at(threads)
    summary = {
        "machine": f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, torch {torch.__version__}",
        "ours_updates_per_s": round(single, 1),
        "ours_configuration": single_key,
        "sb3_updates_per_s": round(sb3, 1),
        "ratio_vs_sb3": round(single / sb3, 2),
        "population_4_learner_updates_per_s": round(best(4)[0], 1),
        "population_8_learner_updates_per_s": round(population_8, 1),
        "population_8_configuration": population_8_key,
        "ratio_population_8_vs_sb3": round(population_8 / sb3, 2),
        "update_gflop": round(flops / 1e9, 4),
        "matmul_gflops": round(results[f"matmul_gflops_{threads}t"], 1),
        "floor_updates_per_s": round(floor, 1),
        "ours_vs_floor": round(floor / single, 2),
        "ours_vs_floor_by_threads": {t: round(floor_at(t) / best_at(t), 2) for t in (1, 2)},
        "raw": {k: round(v, 1) for k, v in results.items()},
    }
    print(
        f"update: {flops / 1e9:.3f} GFLOP -> floor {floor:.0f} updates/s at {summary['matmul_gflops']} GFLOP/s; "
        f"ours is {summary['ours_vs_floor']}x the floor's time"
    )
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
