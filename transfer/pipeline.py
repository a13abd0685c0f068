"""What the two transfer experiments share: budgets, run folders, resumable stages, evaluation, reports.

A run folder holds ``config.json`` (the resolved configuration), ``commands.json`` (the command
that started it, then each that resumed it), ``metrics.jsonl``,
``stages/*`` (checkpoints, the final policies in ``policies/`` and one ``done.json`` per finished
stage), ``rewards.json`` (registry references of the learned rewards), ``results.json``,
``report.md``, ``agreement.json`` (``transfer.agreement``) and ``curves.png``. Every
stage checkpoints as it goes and is skipped once done, so ``--resume RUN_DIR`` continues a run
killed at any moment without redoing finished work.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import shlex
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import torch

import assets
import envs
from envs.ant import FEATURE_SETS, OBSERVATION_NAMES, TORSO_INDICES, TORSO_TEXT, state_reward
from rewards import nets, storage
from rewards.registry import Registry, RegistryError, project_commit
from rewards.wrappers import IncompatibleRewardError, check_compatible
from transfer import __version__
from transfer.agreement import markdown as agreement_markdown
from transfer.agreement import run_agreement, save_policies
from transfer.analysis.stats import ratio_summary
from transfer.cli import ArgumentParser, UsageError, env_name
from transfer.common.checkpoint import latest_checkpoint, write_checkpoint
from transfer.common.metrics import write_jsonl
from transfer.ml_irl import MLIRL, MLIRLConfig
from transfer.recording.heatmaps import (
    APP_ID,
    DEFAULT_PAIRS,
    Slices,
    blueprint,
    log_heatmaps,
    net_reward,
    save_png,
)
from transfer.recording.mcap_files import McapFormatError, TrajectoryWriter, read_demonstrations
from transfer.rollouts import Demonstrations, evaluate
from transfer.sac import SAC, SACConfig

DEFAULT_DEMOS = assets.path("experts/custom_ant/demos.safetensors")

MODES = ("deterministic", "stochastic")
#: Seeds that settings are chosen on; the final table runs once on seeds 100-105, never tuned on.
TUNING_SEEDS = (0, 1, 2, 3, 4, 5)

#: Paper Table 2 (ML-IRL, one expert trajectory): the numbers our ratios are compared with.
PAPER_TABLE_2 = {"ground_truth": 320.15, "reward_transfer": 187.69, "data_transfer": 221.51}


@dataclass
class Budget:
    """How much work each stage gets (per seed)."""

    irl_iterations: int
    """ML-IRL iterations"""
    sac_steps: int
    """env steps per ML-IRL iteration"""
    transfer_steps: int
    """SAC's env steps in the destination (reward transfer, data transfer's retrained read-out,
    the ground truth)"""
    eval_every: int
    """env steps between evaluations of the destination SAC"""
    eval_episodes: int
    """episodes per policy in the final evaluation, the one results are read from"""
    curve_episodes: int
    """episodes per policy in the evaluations before it (the learning curve): they cost as many
    env steps as training itself when as many as the final one's"""
    irl_eval_every: int
    """ML-IRL iterations between evaluations in the destination (data transfer)"""
    irl_checkpoint_every: int
    """ML-IRL iterations between checkpoints (replay buffers included)"""
    irl_record_every: int = 50
    """ML-IRL iterations between MCAP recordings of an agent episode"""


BUDGETS = {
    # End to end in well under 3 minutes on 2 cores: used by the tests.
    "smoke": Budget(irl_iterations=2, sac_steps=500, transfer_steps=1_000, eval_every=500, eval_episodes=2,
                    curve_episodes=1, irl_eval_every=1, irl_checkpoint_every=1, irl_record_every=1),
    # A fifth of the paper's ML-IRL iterations, 150k destination steps.
    "quick": Budget(irl_iterations=100, sac_steps=2_500, transfer_steps=150_000, eval_every=15_000, eval_episodes=20,
                    curve_episodes=5, irl_eval_every=10, irl_checkpoint_every=10, irl_record_every=50),
    # The reference configuration: 500 iterations of 2,500 steps, 250k destination steps.
    "paper": Budget(irl_iterations=500, sac_steps=2_500, transfer_steps=250_000, eval_every=10_000, eval_episodes=20,
                    curve_episodes=5, irl_eval_every=10, irl_checkpoint_every=10, irl_record_every=100),
}  # fmt: skip


# ML-IRL settings that come from the schedule, and the schedule setting to change instead.
SCHEDULED = {
    "ml_irl.iterations": "schedule.irl_iterations",
    "ml_irl.sac_steps": "schedule.sac_steps",
}


@dataclass
class PipelineConfig:
    """Everything a transfer run depends on; saved to ``config.json``."""

    kind: str  # "reward_transfer" or "data_transfer"
    src: str
    dst: str
    seeds: list[int]
    budget: str
    schedule: Budget
    demos: str
    # The expert dataset: the first K episodes of ``demos`` (None: all).
    demo_episodes: int | None = 1
    reward: list[str] | None = None  # existing registry reward instead of stage 1 (reward transfer)
    ml_irl: MLIRLConfig = field(default_factory=MLIRLConfig)
    sac: SACConfig = field(default_factory=SACConfig)  # destination SAC (transfer and ground truth)
    threads: int = 1
    oracle: bool = False
    """reward transfer: also train a SAC in the destination on each seed's oracle-selected
    reward (the iteration with the best true return, as the reference code picked it): a
    labelled read-out that uses the true reward, never the headline"""
    retrain: bool = False
    """data transfer: also train a fresh SAC in the destination on the final learned rewards, a
    second read-out beside ML-IRL's own agent (the paper's number is the agent's)"""


# ---------------------------------------------------------------------------------- config
def apply_override(config: Any, dotted: str, value: str) -> None:
    """Set ``a.b.c=value`` on nested dataclasses, parsing ``value`` as JSON when it is JSON."""
    *path, name = dotted.split(".")
    target = config
    for part in path:
        if not dataclasses.is_dataclass(target) or not hasattr(target, part):
            raise UsageError(f"--set {dotted}: no setting {part!r}")
        target = getattr(target, part)
    if not dataclasses.is_dataclass(target) or name not in {
        f.name for f in dataclasses.fields(target)
    }:
        raise UsageError(f"--set {dotted}: no setting {name!r}")
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        parsed = value
    if name == "obs_indices" and isinstance(parsed, str):  # a named feature set
        if parsed != "all" and parsed not in FEATURE_SETS:
            raise UsageError(
                f"--set {dotted}={value}: a list of indices, all, or one of {', '.join(sorted(FEATURE_SETS))}"
            )
        parsed = FEATURE_SETS.get(parsed)
    current = getattr(target, name)
    if isinstance(current, tuple) and isinstance(parsed, list):
        parsed = tuple(parsed)
    if isinstance(current, float) and isinstance(parsed, int) and not isinstance(parsed, bool):
        parsed = float(parsed)
    if current is not None and parsed is not None and type(parsed) is not type(current):
        raise UsageError(f"--set {dotted}: expected a {type(current).__name__}, got {value!r}")
    setattr(target, name, tuple(parsed) if name == "obs_indices" and parsed is not None else parsed)


def default_config(kind: str, budget: str, **fields: Any) -> PipelineConfig:
    """The configuration a run of ``kind`` at ``budget`` gets without any ``--set``."""
    fields = {
        "src": "custom_ant",
        "dst": "disabled_ant",
        "seeds": [0, 1],
        "demos": str(DEFAULT_DEMOS),
        **fields,
    }
    config = PipelineConfig(
        kind=kind, budget=budget, schedule=dataclasses.replace(BUDGETS[budget]), **fields
    )
    if budget == "smoke":
        config.ml_irl.agent_episodes = 1
        config.ml_irl.sac = SACConfig(learning_starts=500, buffer_size=20_000, compile=False)
        config.sac = SACConfig(learning_starts=500, buffer_size=20_000, compile=False)
    config.ml_irl.iterations = config.schedule.irl_iterations
    config.ml_irl.sac_steps = config.schedule.sac_steps
    return config


def config_from_json(document: dict[str, Any]) -> PipelineConfig:
    ml = document["ml_irl"]
    ml_config = MLIRLConfig(**{**ml, "sac": SACConfig(**{**ml["sac"], "hidden": tuple(ml["sac"]["hidden"])}),
                               "reward_hidden": tuple(ml["reward_hidden"]),
                               "obs_indices": tuple(ml["obs_indices"]) if ml["obs_indices"] is not None else None})  # fmt: skip
    document = {"demo_episodes": None, **document}  # runs from before the setting used them all
    return PipelineConfig(**{**document, "schedule": Budget(**document["schedule"]), "ml_irl": ml_config,
                             "sac": SACConfig(**{**document["sac"], "hidden": tuple(document["sac"]["hidden"])})})  # fmt: skip


def add_common_arguments(parser: ArgumentParser) -> None:
    parser.add_argument(
        "--src",
        type=env_name,
        default="custom_ant",
        help="source environment (where the demonstrations come from)",
    )
    parser.add_argument(
        "--dst",
        type=env_name,
        default="disabled_ant",
        help="destination environment (scored with its true reward)",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=list(TUNING_SEEDS),
        help="seeds, trained together as one population (the six tuning seeds by default; "
        "the final table's held-out seeds are 100-105)",
    )
    parser.add_argument(
        "--budget",
        choices=sorted(BUDGETS),
        default="quick",
        help="smoke: < 3 min; quick: about an hour; paper: the reference's",
    )
    parser.add_argument(
        "--demos",
        type=Path,
        default=DEFAULT_DEMOS,
        help="expert demonstrations (default: the shipped Custom-Ant expert)",
    )
    parser.add_argument(
        "--demo-episodes",
        type=int,
        default=1,
        help="expert trajectories the learner sees: the first K episodes of --demos "
        "(default 1, as the paper's Tables 1 and 2)",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="run folder (default: runs/KIND-SRC-DST-BUDGET)"
    )
    parser.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help="continue a run from its folder",
    )
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override any setting, e.g. ml_irl.reward_lr=3e-4, sac.batch_size=128, schedule.eval_episodes=10")  # fmt: skip
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def resolve(args, kind: str) -> tuple[PipelineConfig, Path]:
    """The run's configuration and folder, from the command line or from ``--resume``."""
    if args.resume is not None:
        # Resolved: baselines/ lies beside the run folder, wherever it was named from.
        run_dir = args.resume.resolve()
        if not (run_dir / "config.json").exists():
            raise UsageError(f"--resume {run_dir}: not a run folder (no config.json)")
        config = config_from_json(storage.read_json(run_dir / "config.json"))
        if config.kind != kind:
            raise UsageError(f"--resume {run_dir}: that is a {config.kind} run")
        return config, run_dir
    if kind == "data_transfer" and envs.resolve_env_id(args.src) == envs.resolve_env_id(args.dst):
        raise UsageError("data transfer needs different --src and --dst")
    run_dir = (
        args.out or Path("runs") / f"{kind.replace('_', '-')}-{args.src}-{args.dst}-{args.budget}"
    ).resolve()
    if len(set(args.seeds)) != len(args.seeds):
        raise UsageError(f"--seeds {' '.join(map(str, args.seeds))}: each seed once")
    if run_dir.exists() and any(run_dir.iterdir()):
        raise UsageError(
            f"{run_dir} already exists: pass --resume {run_dir} to continue it, or another --out"
        )
    if not getattr(args, "reward", None):
        if not Path(args.demos).exists():
            raise UsageError(f"--demos {args.demos}: no such file")
        load_demos(str(args.demos), args.demo_episodes)  # one-line error now rather than later
    config = default_config(kind, args.budget, src=args.src, dst=args.dst, seeds=list(args.seeds),
                            demos=str(args.demos), demo_episodes=args.demo_episodes,
                            reward=reward_versions(args.reward) if getattr(args, "reward", None) else None,
                            threads=args.threads)  # fmt: skip
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--set {item}: use KEY=VALUE")
        if key in SCHEDULED:
            raise UsageError(f"--set {key}: the schedule decides it; set {SCHEDULED[key]}")
        apply_override(config, key, value)
    config.ml_irl.iterations = config.schedule.irl_iterations
    config.ml_irl.sac_steps = config.schedule.sac_steps
    run_dir.mkdir(parents=True, exist_ok=True)
    storage.atomic_write_json(run_dir / "config.json", asdict(config))
    return config, run_dir


def reward_versions(refs: list[str]) -> list[str]:
    """Registry references pinned to the versions they name now (``NAME`` -> ``NAME@3``), so that
    a resume or a later rescoring uses the rewards the run started with."""
    try:
        return [Registry().load(ref).ref for ref in refs]
    except RegistryError as error:
        raise UsageError(str(error)) from None


def load_demos(path: str, episodes: int | None = None) -> Demonstrations:
    """Demonstrations from a safetensors file (``transfer.expert``) or an MCAP recording; only
    the first ``episodes`` of them when given."""
    try:
        if Path(path).suffix == ".mcap":
            demos = read_demonstrations(Path(path))
        else:
            demos = Demonstrations.load(Path(path))
        return demos if episodes is None else demos.first(episodes)
    except (storage.CorruptFileError, McapFormatError, ValueError) as error:
        raise UsageError(f"--demos {path}: {error}") from None


# ---------------------------------------------------------------------------------- stages
class Run:
    """A run folder: stage bookkeeping, metrics log, progress."""

    def __init__(self, config: PipelineConfig, run_dir: Path, progress: bool, prog: str) -> None:
        self.config, self.dir, self.progress = config, run_dir, progress
        # Every command that worked on the run, the one that started it first.
        commands = run_dir / "commands.json"
        self.commands = [*(storage.read_json(commands) if commands.exists() else []),
                         shlex.join([*prog.split(), *sys.argv[1:]])]  # fmt: skip
        storage.atomic_write_json(commands, self.commands)
        self.log = write_jsonl(run_dir / "metrics.jsonl")
        self.started = time.time()
        wall = run_dir / "wall_time.json"
        self.previous_wall_time = storage.read_json(wall)["seconds"] if wall.exists() else 0.0

    def wall_time(self) -> float:
        """Seconds of work on this run, over every process that worked on it."""
        total = self.previous_wall_time + time.time() - self.started
        storage.atomic_write_json(self.dir / "wall_time.json", {"seconds": total})
        return total

    def stage_dir(self, name: str) -> Path:
        return self.dir / "stages" / name

    def done(self, name: str) -> dict[str, Any] | None:
        path = self.stage_dir(name) / "done.json"
        return storage.read_json(path) if path.exists() else None

    def finish(self, name: str, result: dict[str, Any]) -> dict[str, Any]:
        storage.atomic_write_json(self.stage_dir(name) / "done.json", result)
        self.wall_time()
        return result

    def say(self, message: str) -> None:
        print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def evaluate_members(agent: SAC, env: str, episodes: int, seed: int) -> dict[str, list[float]]:
    """Deterministic and stochastic true returns of every member (mean over ``episodes``)."""
    det, sto = [], []
    for member in range(agent.n):
        policy = agent.policy(member)
        rng = np.random.default_rng([seed, member])
        det.append(float(evaluate(policy, env, episodes, seed=seed).mean()))
        sto.append(
            float(
                evaluate(
                    lambda o, p=policy, r=rng: p(o, deterministic=False, rng=r),
                    env,
                    episodes,
                    seed=seed,
                ).mean()
            )
        )
    return {"deterministic": det, "stochastic": sto}


def batched_reward_fn(net_list: list[nets.RewardNet]) -> Callable:
    """A SAC reward_fn where member i of the population is trained on ``net_list[i]``."""
    spec = net_list[0].spec
    weights = [
        torch.stack([n.weights[i].detach() for n in net_list])
        for i in range(len(net_list[0].weights))
    ]
    biases = [
        torch.stack([n.biases[i].detach() for n in net_list])[:, None]
        for i in range(len(net_list[0].biases))
    ]

    def reward_fn(batch):
        actions = batch.actions if spec.inputs == "state_action" else None
        return nets.forward(spec, weights, biases, batch.observations, actions)

    return reward_fn


def recorded_reward(net: nets.RewardNet) -> Callable[[np.ndarray, np.ndarray], float]:
    """The learned r(s) or r(s, a) of one step as a float, for recordings (no autograd)."""
    with_action = net.spec.inputs == "state_action"

    def reward(obs: np.ndarray, action: np.ndarray) -> float:
        actions = torch.as_tensor(action, dtype=torch.float32) if with_action else None
        with torch.no_grad():
            return float(net(torch.as_tensor(obs, dtype=torch.float32), actions))

    return reward


def train_and_evaluate(
    run: Run, stage: str, env: str, rewards: list[nets.RewardNet] | None
) -> dict[str, Any]:
    """SAC from scratch in ``env`` on learned rewards (member i on ``rewards[i]``) or, when None,
    on the true reward; evaluated on the true reward every ``eval_every`` steps, resumable at each
    evaluation point; member 0's last deterministic episode is recorded to ``final-episode.mcap``."""
    reward_fn = batched_reward_fn(rewards) if rewards else None
    if (result := run.done(stage)) is not None:
        run.say(f"{stage}: already done")
        return result
    cfg, schedule = run.config, run.config.schedule
    folder = run.stage_dir(stage)
    if (latest := latest_checkpoint(folder / "checkpoints")) is not None:
        agent, curve = SAC.load(latest / "sac"), storage.read_json(latest / "curve.json")
        run.say(f"{stage}: resuming at step {agent.steps}")
    else:
        agent, curve = SAC(env, cfg.seeds, cfg.sac), []
    while agent.steps < schedule.transfer_steps:
        agent.learn(min(schedule.eval_every, schedule.transfer_steps - agent.steps), reward_fn=reward_fn,
                    progress=run.progress, log=lambda r: run.log({"stage": stage, **r}))  # fmt: skip
        final = agent.steps >= schedule.transfer_steps
        episodes = schedule.eval_episodes if final else schedule.curve_episodes
        point = {"step": agent.steps, **evaluate_members(agent, env, episodes, seed=1_000_000)}
        curve.append(point)
        run.log({"stage": stage, "event": "evaluation", **point})

        def write(checkpoint: Path, curve=curve) -> None:
            agent.save(checkpoint / "sac")  # buffer included: an exact resume
            storage.atomic_write_json(checkpoint / "curve.json", curve)

        write_checkpoint(folder / "checkpoints", f"step-{agent.steps}", write)
        run.say(f"{stage}: step {agent.steps}, true return det {np.mean(point['deterministic']):.1f} "
                f"sto {np.mean(point['stochastic']):.1f}")  # fmt: skip
    net = rewards[0] if rewards else None
    with TrajectoryWriter(folder / "final-episode.mcap", agent.env_id, seed=cfg.seeds[0], policy=f"{stage} (deterministic)",
                          steps=agent.steps) as recorder:  # fmt: skip
        evaluate(agent.policy(0), env, 1, seed=1_000_000, recorder=recorder,
                 learned_reward=recorded_reward(net) if net else None)  # fmt: skip
    save_policies(folder / "policies", [agent.policy(m) for m in range(agent.n)], cfg.seeds,
                  env_id=agent.env_id, steps=agent.steps, stage=stage)  # fmt: skip
    result = run.finish(stage, {"curve": curve, "final": curve[-1]})
    (latest_checkpoint(folder / "checkpoints") / "sac" / "replay_buffer.safetensors").unlink(
        missing_ok=True
    )  # large; no longer needed
    return result


def ground_truth(run: Run, stage: str, env: str) -> dict[str, Any]:
    """The baseline: SAC on the true reward. It is deterministic given the destination, seeds,
    SAC settings, schedule and thread count, so a run reuses the result of an earlier run in the
    same parent folder (``baselines/KEY/``: its curve and final policies) instead of computing it
    again."""
    cfg, schedule = run.config, run.config.schedule
    key = {"env": envs.resolve_env_id(env), "seeds": cfg.seeds, "sac": asdict(cfg.sac), "threads": cfg.threads,
           "steps": schedule.transfer_steps, "eval_every": schedule.eval_every,
           "eval_episodes": schedule.eval_episodes, "curve_episodes": schedule.curve_episodes,
           "version": __version__}  # fmt: skip
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    cache = run.dir.parent / "baselines" / digest / "done.json"
    if run.done(stage) is None and cache.exists():
        run.say(f"{stage}: reusing the ground-truth baseline of {cache.parent}")
        return run.finish(stage, {**storage.read_json(cache), "reused_from": str(cache.parent)})
    result = train_and_evaluate(run, stage, env, rewards=None)
    policies = run.stage_dir(stage) / "policies"
    if not cache.exists() and policies.is_dir() and not (cache.parent / "policies").exists():
        cache.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=cache.parent, prefix=".policies-"))
        shutil.copytree(policies, staging, dirs_exist_ok=True)
        try:  # one rename: a run reusing the baseline never reads half-copied files
            os.rename(staging, cache.parent / "policies")
        except OSError:  # another run got there first, with the same (deterministic) policies
            shutil.rmtree(staging, ignore_errors=True)
    if not cache.exists():
        storage.atomic_write_json(
            cache, {"curve": result["curve"], "final": result["final"], "key": key}
        )
    return result


def ml_irl_stage(
    run: Run, stage: str, env: str, demos: Demonstrations, evaluate_env: str | None
) -> dict[str, Any]:
    """ML-IRL in ``env`` on ``demos``; checkpointed every iteration; evaluated in ``evaluate_env``."""
    if (result := run.done(stage)) is not None:
        run.say(f"{stage}: already done")
        return result
    cfg = run.config
    folder = run.stage_dir(stage)
    if (latest := latest_checkpoint(folder / "checkpoints")) is not None:
        learner, curve = MLIRL.load(latest, demos), storage.read_json(latest / "curve.json")
        run.say(f"{stage}: resuming at iteration {learner.iteration}")
    else:
        try:
            learner, curve = MLIRL(env, demos, cfg.seeds, cfg.ml_irl), []
        except ValueError as error:  # demonstrations or settings that do not fit the environment
            raise UsageError(str(error)) from None

    heatmaps = (
        ant_heatmaps(run, stage, demos) if learner.agent.obs_dim == len(OBSERVATION_NAMES) else None
    )

    def after(learner: MLIRL, metrics: dict[str, Any]) -> None:
        run.log({"stage": stage, "event": "ml_irl", **metrics})
        last = learner.iteration == cfg.ml_irl.iterations
        if heatmaps and (
            learner.iteration % cfg.schedule.irl_eval_every == 0 or last or learner.iteration == 1
        ):
            heatmaps(learner)
        if (
            learner.iteration % cfg.schedule.irl_record_every == 0 or last
        ):  # agent samples, with the learned reward
            net = learner.reward_net(0)
            with TrajectoryWriter(folder / "samples" / f"iteration-{learner.iteration}.mcap", learner.agent.env_id,
                                  seed=cfg.seeds[0], policy="ml_irl agent (stochastic)", iteration=learner.iteration) as recorder:  # fmt: skip
                policy, rng = learner.agent.policy(0), np.random.default_rng(learner.iteration)
                evaluate(lambda o: policy(o, deterministic=False, rng=rng), env, 1, seed=2_000_000, recorder=recorder,
                         learned_reward=recorded_reward(net))  # fmt: skip
        if evaluate_env and (learner.iteration % cfg.schedule.irl_eval_every == 0 or last):
            point = {"iteration": learner.iteration, "step": learner.agent.steps,
                     **evaluate_members(learner.agent, evaluate_env,
                                        cfg.schedule.eval_episodes if last else cfg.schedule.curve_episodes,
                                        seed=1_000_000)}  # fmt: skip
            curve.append(point)
            run.log({"stage": stage, "event": "evaluation", **point})
        if learner.iteration % cfg.schedule.irl_checkpoint_every == 0 or last:

            def write(checkpoint: Path) -> None:
                learner.save(checkpoint, with_buffer=not last)
                storage.atomic_write_json(checkpoint / "curve.json", curve)

            write_checkpoint(folder / "checkpoints", f"iteration-{learner.iteration}", write)

    learner.learn(
        cfg.ml_irl.iterations - learner.iteration, progress=run.progress, on_iteration=after
    )
    exported = run.dir / "rewards.json"
    if exported.exists():  # exported before an interruption: do not store the rewards twice
        refs = storage.read_json(exported)["rewards"]
    else:
        registry = Registry()
        refs, oracle_refs = [], []
        for i, seed in enumerate(cfg.seeds):
            recent = learner.agent.stats.recent[i]
            metrics = {"agent_true_return": float(recent[-1]) if recent else None}
            name = f"{cfg.kind}-{envs.resolve_env_id(env).split('/')[-1]}-seed{seed}"
            refs.append(learner.export(registry, name, member=i, metrics=metrics).ref)
            if cfg.oracle:
                oracle_refs.append(
                    learner.export(registry, f"{name}-oracle", member=i, oracle=True).ref
                )
        document = {"registry": str(registry.root), "rewards": refs}
        storage.atomic_write_json(
            exported, document | ({"oracle_rewards": oracle_refs} if cfg.oracle else {})
        )
    run.say(f"{stage}: learned rewards exported to the registry as {', '.join(refs)}")
    oracle_refs = storage.read_json(exported).get("oracle_rewards", [])
    save_policies(folder / "policies", [learner.agent.policy(m) for m in range(learner.agent.n)], cfg.seeds,
                  env_id=learner.agent.env_id, iteration=learner.iteration, stage=stage)  # fmt: skip
    return run.finish(stage, {"rewards": refs, "oracle_rewards": oracle_refs, "curve": curve,
                              "final": curve[-1] if curve else None})  # fmt: skip


def ant_heatmaps(run: Run, stage: str, demos: Demonstrations) -> Callable[[MLIRL], None]:
    """Log member 0's reward heatmaps on an ``irl_iteration`` timeline to ``heatmaps*.rrd``."""
    slices = Slices.around(demos.observations, DEFAULT_PAIRS, size=48)
    truth = slices.evaluate(state_reward)
    folder = run.stage_dir(stage)
    existing = len(list(folder.glob("heatmaps*.rrd"))) if folder.exists() else 0
    folder.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APP_ID, recording_id=f"{run.dir.name}-{stage}-heatmaps-{existing}")
    rec.save(
        folder / (f"heatmaps-{existing}.rrd" if existing else "heatmaps.rrd"),
        default_blueprint=blueprint(slices),
    )

    def log(learner: MLIRL) -> None:
        rec.set_time("irl_iteration", sequence=learner.iteration)
        learned = slices.evaluate(net_reward(learner.reward_net(0)))
        log_heatmaps(rec, slices, learned, truth)
        rec.flush()
        if (
            learner.iteration == run.config.ml_irl.iterations
        ):  # the final reward, as a picture for the report
            save_png(run.dir / "heatmaps.png", slices, learned, truth,
                     f"learned reward of seed {run.config.seeds[0]} after {learner.iteration} ML-IRL iterations ({learner.agent.env_id})")  # fmt: skip

    return log


def load_rewards(refs: list[str], dst: str) -> list[nets.RewardNet]:
    """Registry rewards checked against the destination's spaces (a clear error if they do not fit)."""
    env = envs.make(dst)
    registry = Registry()
    loaded = []
    for ref in refs:
        try:
            artifact = registry.load(ref)
            check_compatible(artifact.metadata, env.observation_space, env.action_space)
        except (RegistryError, IncompatibleRewardError) as error:
            raise UsageError(str(error)) from None
        loaded.append(artifact.net)
    return loaded


# ---------------------------------------------------------------------------------- report
def write_report(
    run: Run,
    method: str,
    readouts: dict[str, dict[str, Any]],
    baseline: dict[str, Any],
    extra: dict[str, Any],
) -> dict[str, Any]:
    """results.json, report.md (a Table-2-style table with a bootstrap interval over seeds, the
    per-seed values and the reward agreement of ``transfer.agreement``), agreement.json and
    curves.png. ``readouts`` maps a label to a stage result; the first is the headline."""
    cfg = run.config
    summaries = {label: {mode: ratio_summary(cfg.seeds, result["final"][mode], baseline["final"][mode])
                         for mode in MODES} for label, result in readouts.items()}  # fmt: skip
    headline = next(iter(readouts))
    paper_ratio = PAPER_TABLE_2[cfg.kind] / PAPER_TABLE_2["ground_truth"]
    results = {
        "kind": cfg.kind, "src": envs.resolve_env_id(cfg.src), "dst": envs.resolve_env_id(cfg.dst), "seeds": cfg.seeds,
        "budget": cfg.budget, "episodes_per_evaluation": cfg.schedule.eval_episodes,
        "reward_features": reward_features(cfg.ml_irl.obs_indices),
        "headline": headline,
        "results": {label: {mode: summary.to_json() for mode, summary in by_mode.items()}
                    for label, by_mode in summaries.items()},
        "paper": {"ml_irl": PAPER_TABLE_2[cfg.kind], "ground_truth": PAPER_TABLE_2["ground_truth"], "ratio": paper_ratio},
        "curves": {"ground_truth": baseline["curve"], **{label: r["curve"] for label, r in readouts.items()}},
        "wall_time_s": round(run.wall_time(), 1),
        "machine": f"{os.cpu_count()} cores, {platform.machine()}, CPU, torch {torch.__version__}, {cfg.threads} thread(s)",
        "date": time.strftime("%Y-%m-%d"), "project_version": __version__, "project_commit": project_commit(),
        "command": run.commands[0],
        "resumed_with": run.commands[1:],
        **extra,
    }  # fmt: skip
    storage.atomic_write_json(run.dir / "results.json", results)
    title = {"reward_transfer": "Reward transfer", "data_transfer": "Data transfer"}[cfg.kind]
    best = summaries[headline]["deterministic"]
    lines = [
        f"# {title}: {results['src']} -> {results['dst']}",
        "",
        f"**{best.ratio:.2f} of the ground truth** ({best.interval_text()}, worst seed {best.worst_seed}: "
        f"{best.worst:.2f}; {len(cfg.seeds)} seeds, budget `{cfg.budget}`, deterministic policy); the paper "
        f"reports {paper_ratio:.2f}. The reward reads {results['reward_features']}.",
        "",
        f"True return over {cfg.schedule.eval_episodes} episodes of 500 steps per seed at the end of training; mean +- "
        "std over seeds; ratio = mean / mean of SAC on the true reward (the same seeds); 95% interval: paired "
        "percentile bootstrap over seeds (scipy.stats.bootstrap).",
        "",
        "| read-out | policy | return | ground-truth SAC | ratio | 95% CI | worst seed | paper ratio |",
        "|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for label, by_mode in summaries.items():
        for mode, row in by_mode.items():
            interval = f"[{row.interval[0]:.2f}, {row.interval[1]:.2f}]" if row.interval else "n/a"
            lines.append(f"| {label} | {mode} | {row.method_mean:.1f} +- {row.method_std:.1f} | "
                         f"{row.ground_truth_mean:.1f} +- {row.ground_truth_std:.1f} | {row.ratio:.2f} | {interval} | "
                         f"{row.worst:.2f} (seed {row.worst_seed}) | {paper_ratio:.2f} |")  # fmt: skip
    lines += ["", "Per seed (deterministic policy): true return, and its ratio to the same seed's ground truth.", "",
              "| seed | ground-truth SAC | " + " | ".join(summaries) + " |", "|---|---|" + "---|" * len(summaries)]  # fmt: skip
    for i, seed in enumerate(cfg.seeds):
        cells = [f"{by_mode['deterministic'].method[i]:.1f} ({by_mode['deterministic'].per_seed[i]:.2f})"
                 for by_mode in summaries.values()]  # fmt: skip
        lines.append(f"| {seed} | {best.ground_truth[i]:.1f} | " + " | ".join(cells) + " |")
    resumed = (
        f" (resumed {len(run.commands) - 1} time(s), last with `{run.commands[-1]}`)"
        if run.commands[1:]
        else ""
    )
    lines += ["", f"Method: {method}.", f"Command: `{results['command']}`{resumed}", f"Machine: {results['machine']}; wall time "
              f"{results['wall_time_s'] / 60:.1f} min; {results['date']}."]  # fmt: skip
    if cfg.budget != "paper":
        lines += ["", f"Budget `{cfg.budget}` is not the paper's (500 ML-IRL iterations): the README's Table 2 says "
                  "what the `paper` budget gave on held-out seeds, and how well this budget predicts it."]  # fmt: skip
    agreement = run_agreement(run.dir, episodes=min(5, cfg.schedule.eval_episodes))
    lines += ["", agreement_markdown(agreement)]
    (run.dir / "report.md").write_text("\n".join(lines) + "\n")
    plot_curves(
        run.dir / "curves.png",
        title,
        {label: r["curve"] for label, r in readouts.items()},
        baseline["curve"],
    )
    return results


def reward_features(indices: tuple[int, ...] | None) -> str:
    """What a reward reads, in words: all entries, or the named ones."""
    if indices is None:
        return f"all {len(OBSERVATION_NAMES)} observation entries"
    if list(indices) == list(TORSO_INDICES):
        return f"the torso's state only ({len(indices)} entries: observation {TORSO_TEXT})"
    if list(indices) == list(FEATURE_SETS["no_contacts"]):
        return "the 27 joint-space entries (no contact forces)"
    return f"{len(indices)} observation entries {list(indices)}"


def plot_curves(
    path: Path, title: str, method_curves: dict[str, list[dict]], baseline_curve: list[dict]
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    curves = [("ground-truth SAC", baseline_curve), *method_curves.items()]
    for ax, mode in zip(axes, MODES, strict=True):
        for k, (label, curve) in enumerate(curves):
            if not curve:
                continue
            steps = np.array([p["step"] for p in curve])
            values = np.array([p[mode] for p in curve])
            ax.plot(steps, values.mean(1), color=f"C{k}", label=label)
            ax.fill_between(steps, values.min(1), values.max(1), color=f"C{k}", alpha=0.2)
        ax.set_title(f"{title}: {mode} policy")
        ax.set_xlabel("env steps in the destination")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("true return (500 steps)")
    axes[0].legend()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
