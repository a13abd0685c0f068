"""Record a saved policy's episodes to MCAP, with a registry reward beside the true one.

``python -m transfer.record POLICY --env disabled_ant --out FILE.mcap [--reward NAME@VERSION]``
plays ``POLICY`` (a policy file pair ``POLICY.json`` + ``POLICY.safetensors``: a run's
``stages/*/policies/seed-K``, or the shipped expert ``assets/experts/custom_ant/policy``) with its
mean action, episode k reset with seed ``--seed + k``, and writes every step (see
``transfer.recording.mcap_files``); ``--reward`` adds the learned reward of each step. Open the
file with ``python -m transfer.view`` or ``rerun FILE.mcap``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import envs
from rewards import storage
from rewards.registry import Registry, RegistryError
from rewards.wrappers import IncompatibleRewardError, check_compatible
from transfer.cli import (
    ArgumentParser,
    UsageError,
    check_output_file,
    env_name,
    non_negative,
    positive,
    run,
)
from transfer.common.rollouts import evaluate
from transfer.experiments.stages import recorded_reward
from transfer.recording.mcap_files import TrajectoryWriter
from transfer.rl.policy import Policy


def main(args) -> int:
    stem = (
        args.policy.with_suffix("")
        if args.policy.suffix in (".json", ".safetensors")
        else args.policy
    )
    for path in (stem.with_suffix(".json"), stem.with_suffix(".safetensors")):
        if not path.is_file():
            raise UsageError(f"{path}: no such file (POLICY names a .json + .safetensors pair)")
    check_output_file(args.out, "--out", ".mcap")
    try:
        policy = Policy.load(stem)
    except storage.CorruptFileError as error:
        raise UsageError(str(error)) from None
    env = envs.make(args.env)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    if (policy.sizes[0], policy.act_dim) != (obs_dim, act_dim):
        raise UsageError(
            f"{stem}: a policy of {policy.sizes[0]} observations and {policy.act_dim} actions, "
            f"{args.env} has {obs_dim} and {act_dim}"
        )
    learned, reference = None, None
    if args.reward is not None:
        try:
            artifact = Registry().load(args.reward)
            check_compatible(artifact.metadata, env.observation_space, env.action_space)
        except (RegistryError, IncompatibleRewardError) as error:
            raise UsageError(str(error)) from None
        learned, reference = recorded_reward(artifact.net), artifact.ref
    env.close()
    with TrajectoryWriter(
        args.out,
        envs.resolve_env_id(args.env),
        seed=args.seed,
        policy=str(stem),
        **({"reward": reference} if reference else {}),
    ) as writer:
        returns = evaluate(policy, args.env, args.episodes, args.seed, writer, learned)
    print(
        f"wrote {args.out}: {args.episodes} episode(s) of {stem.name} in {args.env}, "
        f"true return {', '.join(f'{r:.1f}' for r in returns)}"
    )
    return 0


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m transfer.record", description=__doc__.split("\n")[0])
    parser.add_argument("policy", type=Path, help="policy file pair, without or with its suffix")
    parser.add_argument("--env", type=env_name, required=True, help="environment to play it in")
    parser.add_argument("--out", type=Path, required=True, help="the .mcap file to write")
    parser.add_argument("--episodes", type=positive, default=1, help="episodes to record")
    parser.add_argument(
        "--seed", type=non_negative, default=0, help="reset seed of the first episode"
    )
    parser.add_argument(
        "--reward",
        default=None,
        help="registry reward (NAME[@VERSION]) recorded beside the true one",
    )
    return parser


if __name__ == "__main__":
    sys.exit(run(main, build_parser()))
