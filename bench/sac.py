"""SAC gradient updates per second: this SAC beside Stable-Baselines-Jax (SBX) and Stable-Baselines3.

Identical settings for all (obs 111 / act 8 as Custom-Ant, (64, 64) ReLU, batch 256, CPU,
replay buffer pre-filled with random transitions, only the update timed, denormals flushed):

- this SAC (the C++ kernel, ``SACConfig(compile=True)``): one update per call (``SAC.update()``,
  as the pipelines run it), 64 updates per call (``SAC.update(count=64)``), and populations of
  4 and 8 learners (learner-updates/s, 64 per call);
- SBX's SAC (JAX): ``train(gradient_steps=1)`` and ``train(gradient_steps=64)``, its fastest
  path (64 updates in one jitted loop);
- Stable-Baselines3's SAC: ``train(gradient_steps=1)``.

The process pins itself to one core (``os.sched_setaffinity``; ``--core``) with one thread in
every library, and times the contenders in alternating windows, ``--rounds`` rounds of
``--seconds`` each, so that other load on the machine falls on all of them alike; a rate is the
median of its rounds. Each update's matrix products (``update_flops``) at the machine's large
matmul rate give the arithmetic floor, for scale. A contender whose package is missing is
skipped (``pip install -e ".[bench]"`` for SB3, ``".[bench-sbx]"`` for SBX).

Run: ``python bench/sac.py [--seconds S] [--rounds R]``. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import statistics
import time
from collections.abc import Callable

# One thread everywhere, set before any of the libraries starts its pools.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault(
    "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
)
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np
import torch

OBS, ACT, HIDDEN, BATCH, BLOCK = 111, 8, (64, 64), 256, 64

#: A contender: a call that takes some updates and returns how many learner-updates it took.
Contender = Callable[[], int]


def ours(members: int, count: int) -> Contender:
    from transfer.rl.sac import SAC, SACConfig

    agent = SAC(
        "custom_ant",
        list(range(members)),
        SACConfig(hidden=HIDDEN, batch_size=BATCH, buffer_size=20_000, compile=True),
    )
    rng = np.random.default_rng(0)
    buf = agent.buffer
    buf.observations[:] = rng.standard_normal(buf.observations.shape)
    buf.next_observations[:] = rng.standard_normal(buf.next_observations.shape)
    buf.actions[:] = rng.uniform(-1, 1, buf.actions.shape)
    buf.rewards[:] = rng.standard_normal(buf.rewards.shape)
    buf.size = buf.capacity

    def call() -> int:
        agent.update(count=count)
        return members * count

    return call


def _filled(model) -> None:
    """5,000 random transitions in an SB3 or SBX model's replay buffer."""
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


def _spaces():
    import gymnasium as gym

    class Spaces(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS,), np.float32)
        action_space = gym.spaces.Box(-1, 1, (ACT,), np.float32)

    return Spaces()


def peer(package: str, gradient_steps: int) -> Contender:
    """SBX's (``package="sbx"``) or SB3's SAC, ``train(gradient_steps)`` per call."""
    from stable_baselines3.common.logger import configure

    if package == "sbx":
        from sbx import SAC as PeerSAC
    else:
        from stable_baselines3 import SAC as PeerSAC
    extra = {} if package == "sbx" else {"device": "cpu"}
    model = PeerSAC(
        "MlpPolicy",
        _spaces(),
        batch_size=BATCH,
        buffer_size=20_000,
        learning_starts=0,
        policy_kwargs={"net_arch": list(HIDDEN)},
        seed=0,
        **extra,
    )
    model.set_logger(configure(None, []))
    _filled(model)

    def call() -> int:
        model.train(gradient_steps=gradient_steps, batch_size=BATCH)
        return gradient_steps

    return call


def rate(fn: Callable[[], object], seconds: float, warmup: int = 20) -> float:
    """Calls of ``fn`` per second over ``seconds``, after ``warmup`` calls (the other benches')."""
    for _ in range(warmup):
        fn()
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        fn()
        count += 1
    return count / elapsed


def window(call: Contender, seconds: float) -> float:
    """Learner-updates per second over one window of at least ``seconds``."""
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        count += call()
    return count / elapsed


def matmul_gflops(seconds: float, size: int = 1024) -> float:
    a, b = torch.randn(size, size), torch.randn(size, size)
    return window(lambda: (a @ b, 1)[1], seconds) * 2 * size**3 / 1e9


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


def contenders() -> tuple[dict[str, Contender], list[str]]:
    """Every contender that can run here, and a note for each one that cannot."""
    builders: dict[str, Callable[[], Contender]] = {
        "ours_1_per_call": lambda: ours(1, 1),
        f"ours_{BLOCK}_per_call": lambda: ours(1, BLOCK),
        f"ours_population_4_{BLOCK}_per_call": lambda: ours(4, BLOCK),
        f"ours_population_8_{BLOCK}_per_call": lambda: ours(8, BLOCK),
        "sbx_1_per_call": lambda: peer("sbx", 1),
        f"sbx_{BLOCK}_per_call": lambda: peer("sbx", BLOCK),
        "sb3_1_per_call": lambda: peer("sb3", 1),
    }
    built, missing = {}, []
    for name, build in builders.items():
        try:
            built[name] = build()
        except ImportError as error:
            missing.append(f"{name}: skipped ({error.name or error} is not installed)")
    return built, missing


def pin(core: int | None) -> str:
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned (no sched_setaffinity here)"
    allowed = sorted(os.sched_getaffinity(0))
    core = allowed[0] if core is None else core
    os.sched_setaffinity(0, {core})
    return f"pinned to core {core}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="one timing window")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds of windows")
    parser.add_argument("--core", type=int, default=None, help="core to pin to (default: first)")
    args = parser.parse_args()
    pinned = pin(args.core)
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)  # as SAC sets it, for every contender alike
    built, missing = contenders()
    for call in built.values():  # warm-up: kernels built, JAX compiled, caches filled
        window(call, 1.0)
    rounds: dict[str, list[float]] = {name: [] for name in built}
    matmul = []
    for r in range(args.rounds):
        matmul.append(matmul_gflops(args.seconds / 4))
        for name, call in built.items():
            rounds[name].append(window(call, args.seconds))
        print(f"round {r + 1}/{args.rounds} done", flush=True)
    rate = {name: statistics.median(values) for name, values in rounds.items()}

    print(f"\n{platform.processor() or platform.machine()}, {pinned}, one thread each")
    print("| SAC | updates/s (median) | rounds' range |")
    print("|---|---|---|")
    for name, values in rounds.items():
        print(f"| {name} | {rate[name]:,.0f} | {min(values):,.0f}-{max(values):,.0f} |")
    for line in missing:
        print(line)
    ratios = {}
    ours_best = max(rate["ours_1_per_call"], rate[f"ours_{BLOCK}_per_call"])
    if f"sbx_{BLOCK}_per_call" in rate:
        sbx_best = max(rate["sbx_1_per_call"], rate[f"sbx_{BLOCK}_per_call"])
        ratios = {
            "ours_vs_sbx_fastest": ours_best / sbx_best,
            "ours_vs_sbx_one_step": ours_best / rate["sbx_1_per_call"],
            "ours_1_per_call_vs_sbx_fastest": rate["ours_1_per_call"] / sbx_best,
            "population_8_vs_sbx_fastest": rate[f"ours_population_8_{BLOCK}_per_call"] / sbx_best,
        }
    if "sb3_1_per_call" in rate:
        ratios["ours_vs_sb3"] = ours_best / rate["sb3_1_per_call"]
    for name, value in ratios.items():
        print(f"{name}: {value:.2f}x")
    flops = update_flops()
    floor = max(matmul) * 1e9 / flops
    print(
        f"update: {flops / 1e9:.4f} GFLOP of products; at the large matmul's {max(matmul):.0f} "
        f"GFLOP/s the floor is {floor:,.0f} updates/s, ours {ours_best / floor:.2f}x of it"
    )
    summary = {
        "machine": f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, torch {torch.__version__}",
        "pinned": pinned,
        "updates_per_s": {k: round(v, 1) for k, v in rate.items()},
        "rounds": {k: [round(x, 1) for x in v] for k, v in rounds.items()},
        "ratios": {k: round(v, 2) for k, v in ratios.items()},
        "matmul_gflops": round(max(matmul), 1),
        "update_gflop": round(flops / 1e9, 4),
        "floor_updates_per_s": round(floor, 1),
        "skipped": missing,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
