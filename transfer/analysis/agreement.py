"""Does a learned reward still rank behaviour as the true reward does, after the robot changed?

A low true return after reward transfer has two possible causes: the learned reward prefers the
wrong behaviour in the destination, or SAC did not find the behaviour it prefers. True returns
alone cannot tell them apart; scoring the same episodes with both rewards can. ``score`` rolls a
policy out once and scores every visited state with the true and with each learned reward.

``python -m transfer.agreement RUN_DIR`` (``run_agreement``) does this for the final policies of a transfer run (SAC
on the learned reward, SAC on the true reward, ML-IRL's agent) and for the expert, all in the
destination, and writes ``agreement.json`` and ``agreement.md``: each policy's true return and
its return under each seed's learned reward, the rank agreement (Kendall's tau) of the two
orderings, and the per-step correlation of the two rewards over all visited states. The
pipelines run it at the end of every run; the command reruns it on any run folder, including the
ones in ``results/``, whose rewards and policies are files in the folder.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

import assets
import envs
from rewards import storage
from rewards.nets import RewardNet
from rewards.registry import Artifact, Registry, RegistryError, load_folder
from transfer.common.checkpoint import latest_checkpoint
from transfer.common.rollouts import AGREEMENT_SEED, PolicyFn, rollout
from transfer.errors import TransferError
from transfer.methods import REWARD_READOUTS, stage_label
from transfer.rl.policy import Policy


class AgreementError(TransferError):
    """A folder that is not a finished transfer run, or has nothing to score."""


@dataclass(frozen=True)
class Scores:
    """Whole episodes of one policy, every step scored by the true reward and by learned ones."""

    episode: np.ndarray  # (steps,): the episode of each step
    true_rewards: np.ndarray  # (steps,)
    learned_rewards: np.ndarray  # (rewards, steps)

    def _returns(self, rewards: np.ndarray) -> float:
        return float(np.bincount(self.episode, weights=rewards).mean())

    @property
    def true_return(self) -> float:
        return self._returns(self.true_rewards)

    @property
    def learned_returns(self) -> list[float]:
        """Mean return under each learned reward."""
        return [self._returns(r) for r in self.learned_rewards]


def score(
    policy: PolicyFn, nets: Sequence[RewardNet], env_name: str, episodes: int, seed: int
) -> Scores:
    """Roll ``policy`` out for ``episodes`` whole episodes (episode k reset with ``seed + k``) and
    score every step with the true reward and with each of ``nets``."""
    steps = [
        (k, obs, action, reward)
        for k, obs, action, reward, _ in rollout(policy, env_name, episodes, seed)
    ]
    obs = torch.as_tensor(np.array([s[1] for s in steps]), dtype=torch.float32)
    actions = torch.as_tensor(np.array([s[2] for s in steps]), dtype=torch.float32)
    with torch.no_grad():
        learned = [
            net(obs, actions if net.spec.inputs == "state_action" else None).double().numpy()
            for net in nets
        ]
    return Scores(
        np.array([s[0] for s in steps]),
        np.array([s[3] for s in steps]),
        np.stack(learned) if learned else np.zeros((0, len(steps))),
    )


def step_correlation(true: np.ndarray, learned: np.ndarray) -> float:
    """Pearson correlation of two rewards over the same steps (nan if either is constant)."""
    if true.std() == 0 or learned.std() == 0:
        return float("nan")
    return float(np.corrcoef(true, learned)[0, 1])


def kendall_tau(x: Sequence[float], y: Sequence[float]) -> float:
    """Kendall's tau-a: (concordant - discordant pairs) / all pairs; 1 when both orders agree."""
    pairs = list(combinations(range(len(x)), 2))
    if not pairs:
        return float("nan")
    signs = [np.sign(x[i] - x[j]) * np.sign(y[i] - y[j]) for i, j in pairs]
    return float(np.sum(signs) / len(pairs))


# ---------------------------------------------------------------------------------- run folders
#: Where a run folder keeps copies of the registry rewards it used, one artifact folder per name
#: (not ``rewards/``: a folder of that name in the working directory would shadow the package).
REWARD_COPIES = "reward_artifacts"


def load_run_reward(run_dir: Path, ref: str) -> Artifact:
    """The reward ``ref`` (``NAME@VERSION``) as the run ``run_dir`` used it: its copy in
    ``RUN_DIR/reward_artifacts/NAME`` when that holds this version, else the registry's. The copy
    comes first so that a run folder resumes and is read on a machine whose registry never held
    (or has lost) its rewards."""
    name, _, version = ref.partition("@")
    copy = run_dir / REWARD_COPIES / name
    try:
        if copy.is_dir():
            artifact = load_folder(copy)
            if not version.isdigit() or artifact.version == int(version):
                return artifact
        return Registry().load(ref)
    except (RegistryError, storage.CorruptFileError) as error:
        raise AgreementError(str(error)) from None


def run_rewards(run_dir: Path) -> tuple[list[str], list[RewardNet]]:
    """A run's learned rewards (``load_run_reward``): the references of ``rewards.json``, or of
    ``--reward`` for a run that transferred registry rewards."""
    if (run_dir / "rewards.json").exists():
        refs = storage.read_json(run_dir / "rewards.json", {"rewards": list})["rewards"]
    else:
        refs = storage.read_json(run_dir / "config.json", {}).get("reward") or []
    if not refs:
        raise AgreementError(f"{run_dir}: no learned rewards (is the run finished?)")
    return refs, [load_run_reward(run_dir, ref).net for ref in refs]


def save_policies(
    folder: Path, policies: Sequence[Policy], seeds: Sequence[int], **meta: Any
) -> None:
    """A stage's final policies as ``folder/seed-K.{json,safetensors}``."""
    folder.mkdir(parents=True, exist_ok=True)
    for policy, seed in zip(policies, seeds, strict=True):
        policy.save(folder / f"seed-{seed}", extra={"seed": seed, **meta})


def stage_policies(stage: Path, seeds: Sequence[int], baselines: Path) -> list[Policy] | None:
    """A finished stage's final policies: its ``policies/`` files, those of the baseline it
    reused (in ``baselines/``, beside the run folder), or (runs from before those files) its
    last checkpoint's, which are then saved as its ``policies/``; None when none is left."""
    done = storage.read_json(stage / "done.json", {})
    baseline = baselines / Path(done.get("reused_from", "none")).name
    for folder in (stage / "policies", baseline / "policies"):
        if all((folder / f"seed-{s}.json").exists() for s in seeds):
            return [Policy.load(folder / f"seed-{s}") for s in seeds]
    # The first runs kept their checkpoints in the stage folder itself.
    checkpoint = latest_checkpoint(stage / "checkpoints") or latest_checkpoint(stage)
    if checkpoint is None:
        return None
    from transfer.rl.sac import SAC  # only for runs without policy files

    agent = SAC.load(checkpoint / "sac", buffer=False)
    policies = [agent.policy(member) for member in range(agent.n)]
    save_policies(
        stage / "policies",
        policies,
        seeds,
        env_id=agent.env_id,
        steps=agent.steps,
        stage=stage.name,
        extracted_from=checkpoint.name,
    )
    return policies


def run_config(run_dir: Path) -> dict[str, Any]:
    """A transfer run's ``config.json`` as saved, checked to name what scoring reads
    (``AgreementError`` otherwise; ``storage.CorruptFileError`` for a damaged file)."""
    config = storage.read_json(Path(run_dir) / "config.json")
    if not isinstance(config, dict) or not {"dst", "seeds", "demos"} <= set(config):
        raise AgreementError(
            f"{run_dir}: not a transfer run folder (config.json lacks dst, seeds or demos)"
        )
    expect = {"dst": str, "seeds": list, "demos": str, "threads": int}
    return storage.check_fields(config, expect, str(Path(run_dir) / "config.json"))


def run_agreement(
    run_dir: Path, episodes: int = 5, seed: int = AGREEMENT_SEED, progress: bool = False
) -> dict[str, Any]:
    """Score a finished run's final destination policies and the expert; see the module doc.
    Raises ``AgreementError`` for a folder that is not a transfer run or has nothing to score, and
    ``storage.CorruptFileError`` for a damaged file."""
    run_dir = Path(run_dir).resolve()
    config = run_config(run_dir)
    dst, seeds = envs.resolve_env_id(config["dst"]), config["seeds"]
    refs, nets = run_rewards(run_dir)
    candidates: list[tuple[str, int | None, PolicyFn]] = []
    notes = []
    for stage in sorted((run_dir / "stages").glob("*")):
        label = stage_label(stage.name.split("_", 1)[-1])
        if label is None:
            continue
        if not (stage / "done.json").exists():
            notes.append(f"{stage.name}: not finished, not scored")
            continue
        policies = stage_policies(stage, seeds, run_dir.parent / "baselines")
        if policies is None:
            notes.append(f"{stage.name}: no policies left to score")
            continue
        candidates += [(label, s, p) for s, p in zip(seeds, policies, strict=True)]
    if not config.get("reward"):  # the run learned from demonstrations: score their expert too
        expert, note = expert_policy(Path(config["demos"]), envs.make(dst))
        if expert is not None:
            candidates.append(expert)
        elif note:
            notes.append(note)
    if not candidates:
        raise AgreementError(f"{run_dir}: no policies to score (is the run finished?)")
    scored = [
        score(policy, nets, dst, episodes, seed)
        for _, _, policy in tqdm(
            candidates, desc="scoring policies", unit="policy", disable=not progress
        )
    ]
    true_rewards = np.concatenate([s.true_rewards for s in scored])  # every scored state
    learned_rewards = np.concatenate([s.learned_rewards for s in scored], axis=1)
    result = {
        "env_id": dst,
        "episodes": episodes,
        "seed": seed,
        "rewards": refs,
        "policies": [
            {
                "policy": label,
                "seed": member_seed,
                "true_return": s.true_return,
                "learned_returns": s.learned_returns,
                "step_correlation": [
                    step_correlation(s.true_rewards, r) for r in s.learned_rewards
                ],
            }
            for (label, member_seed, _), s in zip(candidates, scored, strict=True)
        ],
        "kendall_tau": [
            kendall_tau([s.true_return for s in scored], [s.learned_returns[k] for s in scored])
            for k in range(len(nets))
        ],
        "step_correlation": [step_correlation(true_rewards, r) for r in learned_rewards],
        "notes": notes,
    }
    storage.atomic_write_json(run_dir / "agreement.json", result)
    (run_dir / "agreement.md").write_text(markdown(result) + "\n")
    return result


#: A reward transfer's seed falls short where its policy's true return is under this share of
#: the ground truth's (the same seed's SAC on the true reward).
SHORTFALL = 0.9


def diagnosis(result: dict[str, Any]) -> list[dict[str, Any]]:
    """Whether the reward or the optimiser failed, per seed of a reward transfer scored by
    ``run_agreement``. A seed whose policy on the learned reward reaches ``SHORTFALL`` of the
    ground truth's true return is ``reached``; short of it, its reward (the one it was trained
    on) either pays the ground truth's better policy more than its own (``optimiser``: SAC did
    not find what the reward asks for) or not (``reward``: it pays for the weaker policy)."""
    learned, truth = (
        {p["seed"]: p for p in result["policies"] if p["policy"] == label}
        for label in (REWARD_READOUTS["last"][1], "SAC on the true reward")
    )
    verdicts = []
    for k, seed in enumerate(learned):  # the run's members in order, as its rewards
        if seed not in truth:
            continue
        mine, best = learned[seed], truth[seed]
        reward = k if len(result["rewards"]) > 1 else 0  # one reward per seed, or one for all
        if mine["true_return"] >= SHORTFALL * best["true_return"]:
            verdict = "reached"
        elif best["learned_returns"][reward] > mine["learned_returns"][reward]:
            verdict = "optimiser"
        else:
            verdict = "reward"
        verdicts.append(
            {
                "seed": seed,
                "verdict": verdict,
                "true_returns": [mine["true_return"], best["true_return"]],
                "learned_returns": [
                    mine["learned_returns"][reward],
                    best["learned_returns"][reward],
                ],
            }
        )
    return verdicts


def expert_policy(demos: Path, env: gym.Env) -> tuple[tuple[str, None, Policy] | None, str | None]:
    """The policy that produced a demonstrations file, when it lies beside it (the shipped
    expert) and fits ``env``'s spaces, labelled with the environment it was trained in; else
    None and, when there is something to say, why. A shipped file named by a run made in
    another checkout is found in this one."""
    demos = assets.locate(demos)
    policy_file = demos.parent / "policy"
    if not demos.exists() or not policy_file.with_suffix(".json").exists():
        return None, f"expert: no policy beside {demos}, not scored"
    policy = Policy.load(policy_file)
    meta = storage.read_json(policy_file.with_suffix(".json"), {})  # with the expert's env_id
    fits = policy.sizes[0] == int(np.prod(env.observation_space.shape)) and policy.act_dim == int(
        np.prod(env.action_space.shape)
    )
    if not fits:
        return (
            None,
            f"expert of {meta.get('env_id')}: its spaces do not fit {env.spec.id}, not scored",
        )
    return (f"expert (trained in {meta.get('env_id')})", None, policy), None


def markdown(result: dict[str, Any]) -> str:
    refs = result["rewards"]
    lines = [
        f"## Reward agreement in {result['env_id']}",
        "",
        f"Each final policy, {result['episodes']} episodes (seeds {result['seed']}+k), scored by the true reward "
        "and by each learned reward (its return under that reward; a learned reward is defined up to shift and "
        "scale, so compare orderings, not values).",
        "",
        "| policy | seed | true return | "
        + " | ".join(f"learned return, `{r}`" for r in refs)
        + " |",
        "|---|---|---|" + "---|" * len(refs),
    ]
    for row in result["policies"]:
        seed = "" if row["seed"] is None else str(row["seed"])
        cells = " | ".join(f"{v:.1f}" for v in row["learned_returns"])
        lines.append(f"| {row['policy']} | {seed} | {row['true_return']:.1f} | {cells} |")
    tau = " | ".join(f"{v:+.2f}" for v in result["kendall_tau"])
    corr = " | ".join(f"{v:+.2f}" for v in result["step_correlation"])
    lines += [
        f"| rank agreement with the true return (Kendall's tau) | | | {tau} |",
        f"| per-step correlation with the true reward, all these states | | | {corr} |",
    ]
    lines += [f"\n{note}" for note in result["notes"]]
    return "\n".join(lines)
