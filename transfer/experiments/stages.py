"""The resumable stages of a transfer run: the learner, and SAC in the destination on a learned
or the true reward (the true reward's run is cached and shared: ``baselines.py``).

Each stage checkpoints as it goes (a kill -9 loses at most the work since the last checkpoint),
is skipped once its ``done.json`` exists, and keeps its final policies in ``policies/``. A
checkpoint notes how long the metrics log was; a resume cuts the log back there, and a stage
starting over cuts it back to before its first record, so the log holds each step once.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import torch

import envs
from envs.ant import OBSERVATION_NAMES, state_reward
from rewards import nets, storage
from rewards.registry import Registry, RegistryError
from rewards.wrappers import IncompatibleRewardError, check_compatible
from transfer.analysis.agreement import (
    REWARD_COPIES,
    AgreementError,
    load_run_reward,
    save_policies,
    score,
)
from transfer.common import seeding
from transfer.common.checkpoint import latest_checkpoint, mark_log, rewind_log, write_checkpoint
from transfer.common.rollouts import EVAL_SEED, PICK_SEED, RECORD_SEED, Demonstrations, evaluate
from transfer.common.seeding import Stream
from transfer.experiments.config import MODES, ExperimentError
from transfer.experiments.folders import Run
from transfer.learners import Learner
from transfer.learners.base import RewardLearner
from transfer.learners.registry import learner as method_class
from transfer.learners.sources import union
from transfer.recording.heatmaps import (
    APP_ID,
    DEFAULT_PAIRS,
    Slices,
    blueprint,
    log_grids,
    log_scales,
    net_reward,
    save_png,
)
from transfer.recording.mcap_files import TrajectoryWriter
from transfer.rl.policy import Policy
from transfer.rl.sac import SAC


def evaluate_members(agent: SAC, env: str, episodes: int, seed: int) -> dict[str, list[float]]:
    """Deterministic and stochastic true returns of every member (mean over ``episodes``)."""
    policies = [agent.policy(m) for m in range(agent.n)]
    return evaluate_policies(policies, agent.seeds, env, episodes, seed)


def evaluate_learner(learner: Learner, env: str | list[str], episodes: int) -> dict[str, Any]:
    """``evaluate_members`` of the learner's agent in ``env``; with a list, one environment per
    source (``transfer.learners.sources``), each source's agents in their own, the first's as
    the result's ``deterministic`` and ``stochastic`` (as a single-source run's), every
    source's in ``sources``."""
    if isinstance(env, str):
        return evaluate_members(learner.agent, env, episodes, seed=EVAL_SEED)
    per_source = [
        {
            "env": source.agent.env_id,
            **evaluate_members(source.agent, name, episodes, seed=EVAL_SEED),
        }
        for source, name in zip(learner.sources, env, strict=True)
    ]
    return {mode: per_source[0][mode] for mode in MODES} | {"sources": per_source}


def evaluate_policies(
    policies: list[Policy], seeds: list[int], env: str, episodes: int, seed: int
) -> dict[str, list[float]]:
    """Deterministic and stochastic true returns of each policy (mean over ``episodes``, reset
    with ``seed + k``), the stochastic ones with the action noise of the seed the policy was
    trained from (``seeds``), so that a policy reads out the same alone or among others."""
    det, sto = [], []
    for policy, trained_from in zip(policies, seeds, strict=True):
        rng = seeding.rng(trained_from, Stream.EVAL_NOISE, seed)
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
    """A SAC reward_fn where member i of the population is trained on ``net_list[i]``: one
    batched forward pass, then each member's own output standardization."""
    base = dataclasses.replace(net_list[0].spec, out_shift=0.0, out_scale=1.0)
    if any(dataclasses.replace(n.spec, out_shift=0.0, out_scale=1.0) != base for n in net_list):
        raise ExperimentError("the rewards of one run must share inputs, layers and normalization")
    weights = [
        torch.stack([n.weights[i].detach() for n in net_list])
        for i in range(len(net_list[0].weights))
    ]
    biases = [
        torch.stack([n.biases[i].detach() for n in net_list])[:, None]
        for i in range(len(net_list[0].biases))
    ]
    shift = torch.tensor([[n.spec.out_shift] for n in net_list])
    scale = torch.tensor([[n.spec.out_scale] for n in net_list])

    def reward_fn(batch):
        actions = batch.actions if base.inputs == "state_action" else None
        return (nets.forward(base, weights, biases, batch.observations, actions) - shift) / scale

    return reward_fn


def recorded_reward(net: nets.RewardNet) -> Callable[[np.ndarray, np.ndarray], float]:
    """The learned r(s) or r(s, a) of one step as a float, for recordings (no autograd)."""
    with_action = net.spec.inputs == "state_action"

    def reward(obs: np.ndarray, action: np.ndarray) -> float:
        actions = torch.as_tensor(action, dtype=torch.float32) if with_action else None
        with torch.no_grad():
            return float(net(torch.as_tensor(obs, dtype=torch.float32), actions))

    return reward


#: Episodes on which each restart's deterministic policy is scored by its learned reward.
PICK_EPISODES = 5


def restart_seeds(seeds: list[int], restarts: int) -> list[int]:
    """The destination SAC's population when each learned reward trains ``restarts`` SACs:
    restart 0 is the seeds themselves, restart r of seed s is seeded from its ``Stream.RESTART``
    stream; member r * len(seeds) + i is restart r on reward i."""
    derived = [
        seeding.derived_seed(s, Stream.RESTART, r) for r in range(1, restarts) for s in seeds
    ]
    return list(seeds) + derived


def pick_restarts(
    agent: SAC, rewards: list[nets.RewardNet], env: str
) -> tuple[list[int], list[list[float]]]:
    """Per learned reward, the member (restart) whose deterministic policy scores highest under
    that reward over ``PICK_EPISODES`` episodes; and every restart's learned return (restarts x
    rewards). Only the learned reward is looked at, never the true one."""
    n = len(rewards)
    learned = [
        [
            score(
                agent.policy(r * n + i), [rewards[i]], env, PICK_EPISODES, PICK_SEED
            ).learned_returns[0]
            for i in range(n)
        ]
        for r in range(agent.n // n)
    ]
    picked = [int(np.argmax([row[i] for row in learned])) * n + i for i in range(n)]
    return picked, learned


def train_and_evaluate(
    run: Run, stage: str, env: str, rewards: list[nets.RewardNet] | None
) -> dict[str, Any]:
    """SAC from scratch in ``env`` on learned rewards (member i on ``rewards[i]``) or, when None,
    on the true reward; evaluated on the true reward every ``eval_every`` steps, resumable at each
    evaluation point; member 0's last deterministic episode is recorded to ``final-episode.mcap``.
    With ``restarts`` > 1 each learned reward trains that many SACs and the result is, per
    reward, the one it scores highest (``pick_restarts``)."""
    if (result := run.done(stage)) is not None:
        run.say(f"{stage}: already done")
        return result
    cfg, schedule = run.config, run.config.schedule
    restarts = cfg.restarts if rewards else 1
    reward_fn = batched_reward_fn(rewards * restarts) if rewards else None
    folder = run.stage_dir(stage)
    if (latest := latest_checkpoint(folder / "checkpoints")) is not None:
        agent, curve = SAC.load(latest / "sac"), storage.read_json(latest / "curve.json")
        rewind_log(latest, run.log_path)
        run.say(f"{stage}: resuming at step {agent.steps}")
    else:
        agent, curve = SAC(env, restart_seeds(cfg.seeds, restarts), cfg.sac), []
        run.restart_log(stage)
    while agent.steps < schedule.transfer_steps:
        agent.learn(
            min(schedule.eval_every, schedule.transfer_steps - agent.steps),
            reward_fn=reward_fn,
            progress=run.progress,
            log=lambda r: run.log({"stage": stage, **r}),
        )
        final = agent.steps >= schedule.transfer_steps
        episodes = schedule.eval_episodes if final else schedule.curve_episodes
        point = {"step": agent.steps, **evaluate_members(agent, env, episodes, seed=EVAL_SEED)}
        curve.append(point)
        run.log({"stage": stage, "event": "evaluation", **point})

        def write(checkpoint: Path, curve=curve) -> None:
            agent.save(checkpoint / "sac")  # buffer included: an exact resume
            storage.atomic_write_json(checkpoint / "curve.json", curve)
            mark_log(checkpoint, run.log_path)

        write_checkpoint(folder / "checkpoints", f"step-{agent.steps}", write, run.say)
        run.wall_time()
        run.say(
            f"{stage}: step {agent.steps}, true return det {np.mean(point['deterministic']):.1f} "
            f"sto {np.mean(point['stochastic']):.1f}"
        )
    members, extra = list(range(len(cfg.seeds))), {}
    if restarts > 1:
        members, learned = pick_restarts(agent, rewards, env)
        extra = {"restarts": {"picked": members, "learned_returns": learned, "curve": curve}}
        run.say(
            f"{stage}: picked restarts {[m // len(cfg.seeds) for m in members]} by learned return"
        )
        curve = [
            {
                "step": point["step"],
                **{mode: [point[mode][m] for m in members] for mode in MODES},
            }
            for point in curve
        ]
    net = rewards[0] if rewards else None
    with TrajectoryWriter(
        folder / "final-episode.mcap",
        agent.env_id,
        seed=cfg.seeds[0],
        policy=f"{stage} (deterministic)",
        steps=agent.steps,
    ) as recorder:
        evaluate(
            agent.policy(members[0]),
            env,
            1,
            seed=EVAL_SEED,
            recorder=recorder,
            learned_reward=recorded_reward(net) if net else None,
        )
    save_policies(
        folder / "policies",
        [agent.policy(m) for m in members],
        cfg.seeds,
        env_id=agent.env_id,
        steps=agent.steps,
        stage=stage,
    )
    result = run.finish(stage, {"curve": curve, "final": curve[-1], **extra})
    (latest_checkpoint(folder / "checkpoints") / "sac" / "replay_buffer.safetensors").unlink(
        missing_ok=True
    )  # large; no longer needed
    return result


#: What a learner stage does after each iteration: one job per callback, called in order.
Job = Callable[[Learner, dict[str, Any]], None]


def _due(learner: Learner, cfg, every: int) -> bool:
    return learner.iteration % every == 0 or learner.iteration == cfg.learner.iterations


def log_metrics(run: Run, stage: str, method: str) -> Job:
    """Each iteration's metrics, to the run's log."""

    def job(learner: Learner, metrics: dict[str, Any]) -> None:
        run.log({"stage": stage, "event": "learner", "method": method, **metrics})

    return job


def heatmap_job(cfg, heatmaps: Callable[[Learner], None]) -> Job:
    """The learned reward's heatmaps at the first iteration and at every evaluation's."""

    def job(learner: Learner, metrics: dict[str, Any]) -> None:
        if learner.iteration == 1 or _due(learner, cfg, cfg.schedule.irl_eval_every):
            heatmaps(learner)

    return job


def record_job(cfg, folder: Path, env: str, method: str, learns_reward: bool) -> Job:
    """Every ``irl_record_every`` iterations an agent episode to MCAP, with the learned reward
    beside the true one where there is one."""

    def job(learner: Learner, metrics: dict[str, Any]) -> None:
        if not _due(learner, cfg, cfg.schedule.irl_record_every):
            return
        net = learner.reward_net(0) if learns_reward else None
        with TrajectoryWriter(
            folder / "samples" / f"iteration-{learner.iteration}.mcap",
            learner.agent.env_id,
            seed=cfg.seeds[0],
            policy=f"{method} agent (stochastic)",
            iteration=learner.iteration,
        ) as recorder:
            policy = learner.agent.policy(0)
            rng = seeding.rng(cfg.seeds[0], Stream.RECORD_NOISE, learner.iteration)
            evaluate(
                lambda o: policy(o, deterministic=False, rng=rng),
                env,
                1,
                seed=RECORD_SEED,
                recorder=recorder,
                learned_reward=recorded_reward(net) if net else None,
            )

    return job


def evaluation_job(run: Run, stage: str, evaluate_env: str | list[str], curve: list) -> Job:
    """Every ``irl_eval_every`` iterations a point of the learner's curve (the last one with
    the final evaluation's episodes)."""
    cfg = run.config

    def job(learner: Learner, metrics: dict[str, Any]) -> None:
        if not _due(learner, cfg, cfg.schedule.irl_eval_every):
            return
        last = learner.iteration == cfg.learner.iterations
        episodes = cfg.schedule.eval_episodes if last else cfg.schedule.curve_episodes
        point = {
            "iteration": learner.iteration,
            "step": learner.agent.steps,
            **evaluate_learner(learner, evaluate_env, episodes),
        }
        curve.append(point)
        run.log({"stage": stage, "event": "evaluation", **point})

    return job


def checkpoint_job(run: Run, folder: Path, curve: list) -> Job:
    """Every ``irl_checkpoint_every`` iterations a checkpoint with the curve so far (the last
    one without the replay buffer), and the run's wall time."""
    cfg = run.config

    def job(learner: Learner, metrics: dict[str, Any]) -> None:
        if not _due(learner, cfg, cfg.schedule.irl_checkpoint_every):
            return
        last = learner.iteration == cfg.learner.iterations

        def write(checkpoint: Path) -> None:
            learner.save(checkpoint, with_buffer=not last)
            storage.atomic_write_json(checkpoint / "curve.json", curve)
            mark_log(checkpoint, run.log_path)

        write_checkpoint(folder / "checkpoints", f"iteration-{learner.iteration}", write, run.say)
        run.wall_time()

    return job


def learner_stage(
    run: Run,
    stage: str,
    env: str | list[str],
    demos: Demonstrations | list[Demonstrations],
    evaluate_env: str | list[str] | None,
    closest: bool = False,
) -> dict[str, Any]:
    """The run's method (``config.method``) in ``env`` on ``demos``; checkpointed; evaluated in
    ``evaluate_env``; its rewards (for a method that learns one) exported to the registry; with
    ``closest``, its agents closest to the expert's states too (``closest_agents``). Several
    sources: lists of environments, demonstrations and evaluation environments, one of each
    per source (``evaluate_learner``); the recordings are the first source's agent's."""
    if (result := run.done(stage)) is not None:
        run.say(f"{stage}: already done")
        return result
    cfg = run.config
    method = method_class(cfg.method)
    folder = run.stage_dir(stage)
    if (latest := latest_checkpoint(folder / "checkpoints")) is not None:
        learner, curve = method.load(latest, demos), storage.read_json(latest / "curve.json")
        rewind_log(latest, run.log_path)
        run.say(f"{stage}: resuming at iteration {learner.iteration}")
    else:
        run.restart_log(stage)
        try:
            learner, curve = method(env, demos, cfg.seeds, cfg.learner), []
        except ValueError as error:  # demonstrations or settings that do not fit the environment
            raise ExperimentError(str(error)) from None

    heatmaps = (
        ant_heatmaps(run, stage, demos if isinstance(demos, Demonstrations) else union(demos))
        if method.learns_reward and learner.agent.obs_dim == len(OBSERVATION_NAMES)
        else None
    )
    first_env = env if isinstance(env, str) else env[0]
    jobs = [
        log_metrics(run, stage, method.method),
        *([heatmap_job(cfg, heatmaps)] if heatmaps else []),
        record_job(cfg, folder, first_env, method.method, method.learns_reward),
        *([evaluation_job(run, stage, evaluate_env, curve)] if evaluate_env else []),
        checkpoint_job(run, folder, curve),  # last: it saves the curve the evaluation extended
    ]

    def after(learner: Learner, metrics: dict[str, Any]) -> None:
        for job in jobs:
            job(learner, metrics)

    learner.learn(
        cfg.learner.iterations - learner.iteration, progress=run.progress, on_iteration=after
    )
    policies = [learner.agent.policy(m) for m in range(learner.agent.n)]
    save_policies(
        folder / "policies",
        policies,
        cfg.seeds,
        env_id=learner.agent.env_id,
        iteration=learner.iteration,
        stage=stage,
    )
    picked = closest_agents(run, stage, learner, evaluate_env, curve) if closest else None
    if not method.learns_reward:
        return run.finish(
            stage,
            {"rewards": [], "readouts": {}, "curve": curve, "final": curve[-1] if curve else None},
        )
    exported = run.dir / "rewards.json"
    if not exported.exists():  # else exported before an interruption: not stored twice
        registry = Registry()
        refs = {readout: [] for readout in cfg.readouts}
        for i, seed in enumerate(cfg.seeds):
            recent = learner.agent.stats.recent[i]
            metrics = {"agent_true_return": float(recent[-1]) if recent else None}
            where = [env] if isinstance(env, str) else env  # several sources: each named
            where = "_and_".join(envs.resolve_env_id(e).split("/")[-1] for e in where)
            name = f"{cfg.kind}-{where}-seed{seed}"
            for readout in cfg.readouts:
                suffix = "" if readout == "last" else f"-{readout}"
                refs[readout].append(
                    learner.export(registry, name + suffix, i, metrics, readout).ref
                )
        storage.atomic_write_json(
            exported,
            {"registry": str(registry.root), "rewards": refs[cfg.readouts[0]], "readouts": refs},
        )
    document = storage.read_json(exported)
    keep_rewards(run.dir, [ref for refs in document["readouts"].values() for ref in refs])
    run.say(
        f"{stage}: learned rewards exported to the registry as {', '.join(document['rewards'])}"
    )
    return run.finish(
        stage,
        {
            "rewards": document["rewards"],
            "readouts": document["readouts"],
            "curve": curve,
            "final": curve[-1] if curve else None,
            "closest": picked,
        },
    )


def policies_in_env(run: Run, stage: str, trained_in: str, env: str) -> dict[str, Any]:
    """The final policies of stage ``trained_in`` evaluated in ``env`` with the true reward, as
    a final evaluation is (``eval_episodes``, deterministic and stochastic). For a policy-only
    method (BC), trained on the source's demonstrations alone, in the source environment this is
    Table 1's measure."""
    if (result := run.done(stage)) is not None:
        run.say(f"{stage}: already done")
        return result
    cfg = run.config
    folder = run.stage_dir(trained_in) / "policies"
    policies = [Policy.load(folder / f"seed-{seed}") for seed in cfg.seeds]
    final = evaluate_policies(policies, cfg.seeds, env, cfg.schedule.eval_episodes, EVAL_SEED)
    return run.finish(stage, {"env": envs.resolve_env_id(env), "final": final})


def closest_agents(
    run: Run, stage: str, learner: Learner, evaluate_env: str | None, curve: list[dict]
) -> dict[str, Any] | None:
    """The agents of the iterations whose states came closest to the expert's (a learner with
    a reward around SAC: ``READOUTS``): saved beside the final ones (``policies-closest``) and
    evaluated as the final ones are (a member picked at the last iteration is the final agent:
    its final evaluation, ``curve[-1]``, serves), with the iteration and distance that picked
    each."""
    if not isinstance(learner, RewardLearner) or evaluate_env is None:
        return None
    cfg = run.config
    policies = [learner.closest_policy(m) for m in range(learner.agent.n)]
    save_policies(
        run.stage_dir(stage) / "policies-closest",
        policies,
        cfg.seeds,
        env_id=learner.agent.env_id,
        iteration=learner.iteration,
        stage=stage,
    )
    again = [m for m, k in enumerate(learner.closest.iteration) if k + 1 != learner.iteration]
    fresh = evaluate_policies(
        [policies[m] for m in again],
        [learner.agent.seeds[m] for m in again],
        evaluate_env,
        cfg.schedule.eval_episodes,
        EVAL_SEED,
    )
    final = {"step": learner.agent.steps}
    for mode, values in fresh.items():
        final[mode] = list(curve[-1][mode])
        for m, value in zip(again, values, strict=True):
            final[mode][m] = value
    return {
        "final": final,
        # as the metrics log numbers it: the iteration whose SAC phase trained this agent
        "iteration": [k + 1 for k in learner.closest.iteration],
        "state_distance": (-learner.closest.score).tolist(),
    }


def ant_heatmaps(run: Run, stage: str, demos: Demonstrations) -> Callable[[Learner], None]:
    """Log member 0's reward heatmaps on an ``irl_iteration`` timeline to ``heatmaps*.rrd``."""
    slices = Slices.around(demos.observations, DEFAULT_PAIRS)
    truth = slices.evaluate(state_reward)
    folder = run.stage_dir(stage)
    existing = len(list(folder.glob("heatmaps*.rrd"))) if folder.exists() else 0
    folder.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APP_ID, recording_id=f"{run.dir.name}-{stage}-heatmaps-{existing}")
    rec.set_log_time_enabled(False)  # one timeline: irl_iteration
    rec.save(
        folder / (f"heatmaps-{existing}.rrd" if existing else "heatmaps.rrd"),
        default_blueprint=blueprint(slices),
    )
    log_scales(rec, slices)
    log_grids(rec, slices, "true", truth, static=True)

    def log(learner: Learner) -> None:
        rec.set_time("irl_iteration", sequence=learner.iteration)
        learned = slices.evaluate(net_reward(learner.reward_net(0)))
        log_grids(rec, slices, "learned", learned)
        rec.flush()
        if (
            learner.iteration == run.config.learner.iterations
        ):  # the final reward, as a picture for the report
            save_png(
                run.dir / "heatmaps.png",
                slices,
                learned,
                truth,
                f"learned reward of seed {run.config.seeds[0]} after {learner.iteration} {run.config.method} iterations ({learner.agent.env_id})",
            )

    return log


def keep_rewards(run_dir: Path, refs: list[str]) -> None:
    """Copies of the registry rewards ``refs`` in ``run_dir/reward_artifacts/NAME`` (skipping those already
    there), so that a run folder is read without the registry it was made with (``transfer.
    agreement``, ``transfer.inspect``, a colleague's checkout). Each copy appears whole or not at
    all: written beside its place, then renamed."""
    registry = Registry()
    for ref in dict.fromkeys(refs):
        copy = run_dir / REWARD_COPIES / ref.split("@")[0]
        if copy.is_dir():
            continue
        copy.parent.mkdir(parents=True, exist_ok=True)
        partial = Path(tempfile.mkdtemp(dir=copy.parent, prefix=f".{copy.name}-"))
        registry.export(ref, partial)
        os.replace(partial, copy)


def load_rewards(refs: list[str], dst: str, run_dir: Path | None = None) -> list[nets.RewardNet]:
    """Rewards checked against the destination's spaces (a clear error if they do not fit): a
    run's own copies where ``run_dir`` has them (``load_run_reward``), else the registry's."""
    env = envs.make(dst)
    loaded = []
    for ref in refs:
        try:
            artifact = load_run_reward(run_dir, ref) if run_dir else Registry().load(ref)
            check_compatible(artifact.metadata, env.observation_space, env.action_space)
        except (AgreementError, RegistryError, IncompatibleRewardError) as error:
            raise ExperimentError(str(error)) from None
        loaded.append(artifact.net)
    return loaded
