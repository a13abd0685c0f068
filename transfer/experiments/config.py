"""What a transfer run depends on: budgets, the resolved configuration, ``--set`` overrides.

The configuration is saved to ``config.json`` and read back by ``--resume``; a setting is named by
its dotted path in the nested dataclasses (``learner.reward_lr``, ``sac.batch_size``,
``schedule.eval_episodes``), and ``apply_override`` is the one way every command sets one.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import typing
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym

import assets
import envs
from envs.ant import FEATURE_SETS
from transfer.common.structs import convert, describe, from_dict, matches, type_error
from transfer.errors import ConfigError, TransferError
from transfer.learners.base import READOUTS
from transfer.learners.config import LearnerConfig
from transfer.learners.registry import env_family, learner, reference
from transfer.rl.sac import SACConfig

#: The environments whose observations have the ants' 111 named entries: both ants and their
#: variants, a user's spec variant included once it is resolved (the same set as envs').
ANTS = envs.ANT_IDS


class ExperimentError(TransferError):
    """Input an experiment cannot run with: demonstrations, rewards or settings that do not fit.
    The command line turns it into a one-line error (exit code 2)."""


DEFAULT_DEMOS = assets.path("experts/custom_ant/demos.safetensors")

MODES = ("deterministic", "stochastic")
#: Seeds that settings are chosen on.
TUNING_SEEDS = (0, 1, 2, 3, 4, 5)
#: Seeds the final table runs on once, with the default configuration; never tuned on.
HELD_OUT_SEEDS = (100, 101, 102, 103, 104, 105)
#: A second held-out pool, untouched, for a default chosen after a run on the first was looked
#: at (a diagnosis of a held-out run is a look at those seeds: they cannot judge what it chose).
FRESH_SEEDS = (200, 201, 202, 203, 204, 205)
#: A third untouched pool, for the final table of the defaults chosen after the first of the
#: fresh pool's runs: a diagnosis of its seeds 200-201 pointed at the features later chosen.
FINAL_SEEDS = (300, 301, 302, 303, 304, 305)
#: Untouched until the new tasks' final tables (the matrix, the rewards of several sources, the
#: maze), each run once with the settings chosen on the tuning seeds.
NEW_TASKS_SEEDS = (400, 401, 402, 403, 404, 405)
#: Every pool by name: a table never merges rows of different pools.
SEED_POOLS = {
    "tuning": TUNING_SEEDS,
    "held-out": HELD_OUT_SEEDS,
    "fresh": FRESH_SEEDS,
    "final": FINAL_SEEDS,
    "new-tasks": NEW_TASKS_SEEDS,
}

#: The paper's Table 2 ground truth: SAC on the true reward in Disabled-Ant (each method's own
#: row is its learner's ``paper_table_2``).
PAPER_GROUND_TRUTH = 320.15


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
    "smoke": Budget(
        irl_iterations=2,
        sac_steps=500,
        transfer_steps=1_000,
        eval_every=500,
        eval_episodes=2,
        curve_episodes=1,
        irl_eval_every=1,
        irl_checkpoint_every=1,
        irl_record_every=1,
    ),
    # A fifth of the paper's ML-IRL iterations, 150k destination steps.
    "quick": Budget(
        irl_iterations=100,
        sac_steps=2_500,
        transfer_steps=150_000,
        eval_every=15_000,
        eval_episodes=20,
        curve_episodes=5,
        irl_eval_every=10,
        irl_checkpoint_every=10,
        irl_record_every=50,
    ),
    # The reference configuration: 500 iterations of 2,500 steps, 250k destination steps.
    "paper": Budget(
        irl_iterations=500,
        sac_steps=2_500,
        transfer_steps=250_000,
        eval_every=10_000,
        eval_episodes=20,
        curve_episodes=5,
        irl_eval_every=10,
        irl_checkpoint_every=10,
        irl_record_every=100,
    ),
}


# ML-IRL settings that come from the schedule, and the schedule setting to change instead.
SCHEDULED = {
    "learner.iterations": "schedule.irl_iterations",
    "learner.sac_steps": "schedule.sac_steps",
}
#: Settings that a command-line option decides, and that option.
BY_OPTION = {
    "kind": "the command",
    "src": "--src",
    "dst": "--dst",
    "seeds": "--seeds",
    "budget": "--budget",
    "schedule": "--budget and schedule.FIELD",
    "demos": "--demos",
    "demo_episodes": "--demo-episodes",
    "reward": "--reward",
    "threads": "--threads",
    "method": "--method",  # it picks the defaults the other settings start from
    "sources": "--src",
    "source_demos": "--demos",
}
#: Every setting that ``--set`` refuses, with what sets it instead.
REFUSED = {
    **{key: f"the schedule decides it; set {path}" for key, path in SCHEDULED.items()},
    **{key: f"{option} sets it" for key, option in BY_OPTION.items()},
}
KINDS = ("reward_transfer", "data_transfer")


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
    method: str = "ml_irl"
    """the learner: a name of ``transfer.learners.METHODS``, or ``MODULE:CLASS`` for one outside
    the package (``transfer.learners.registry``)"""
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    """the learner's settings (``learner.reward_lr``, ``learner.sac.batch_size``...), from the
    method's own defaults (``Method.defaults``)"""
    sac: SACConfig = field(default_factory=SACConfig)  # destination SAC (transfer and ground truth)
    threads: int = 1
    readouts: list[str] = field(default_factory=lambda: ["last"])
    """reward transfer: the read-outs of each seed's learned reward that a SAC is trained on in
    the destination, each its own labelled row, the first the headline: ``last``, ``average``,
    ``standardized``, ``closest`` or ``oracle`` (``transfer.learners.base``; the oracle is
    picked by the true return, so never the headline)"""
    retrain: bool = False
    """data transfer: also train a fresh SAC in the destination on the final learned rewards, a
    second read-out beside ML-IRL's own agent (the paper's number is the agent's)"""
    restarts: int = 1
    """SAC runs in the destination per learned reward, each from its own seed; the read-out is
    the run whose deterministic policy that learned reward scores highest (``PICK_EPISODES``
    episodes): a pick a user can make, since it looks at the learned reward, not the true one"""
    sources: list[str] = field(default_factory=list)
    """several source environments (``--src A,B``), in order, ``src`` the first; empty for one
    (``transfer.experiments.sources``)"""
    source_demos: list[str] = field(default_factory=list)
    """each source's demonstrations, in the order of ``sources``, ``demos`` the first's"""


def apply_override(config: Any, dotted: str, value: str) -> None:
    """Set ``a.b.c=value`` on nested dataclasses, parsing ``value`` as JSON when it is JSON."""
    *path, name = dotted.split(".")
    target = config
    for part in path:
        if not dataclasses.is_dataclass(target) or not hasattr(target, part):
            raise ConfigError(f"--set {dotted}: no setting {part!r}")
        target = getattr(target, part)
    if not dataclasses.is_dataclass(target) or name not in {
        f.name for f in dataclasses.fields(target)
    }:
        raise ConfigError(f"--set {dotted}: no setting {name!r}")
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        parsed = value
    if name == "obs_indices" and isinstance(parsed, str):  # a named feature set
        if parsed != "all" and parsed not in FEATURE_SETS:
            raise ConfigError(
                f"--set {dotted}={value}: a list of indices, all, or one of {', '.join(sorted(FEATURE_SETS))}"
            )
        parsed = FEATURE_SETS.get(parsed)
    hint = typing.get_type_hints(type(target))[name]
    if dataclasses.is_dataclass(getattr(target, name)):
        raise ConfigError(f"--set {dotted}: a group of settings; set its entries ({dotted}.KEY)")
    parsed = convert(hint, parsed)
    if not matches(hint, parsed):
        raise ConfigError(f"--set {dotted}={value}: expected {describe(hint)}")
    setattr(target, name, parsed)


def default_config(kind: str, budget: str, **fields: Any) -> PipelineConfig:
    """The configuration a run of ``kind`` at ``budget`` gets without any ``--set``: the
    learner's settings are its method's defaults for the environments' family and the budget
    (``Method.defaults``), as ``transfer.irl`` builds them."""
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
    method = learner(config.method)  # ConfigError for an unknown one
    config.method = reference(method)
    config.learner = method.defaults(env_family(config.src, config.dst), budget)
    if budget == "smoke":
        config.sac = SACConfig(learning_starts=500, buffer_size=20_000, compile=False)
    config.learner.iterations = config.schedule.irl_iterations
    config.learner.sac_steps = config.schedule.sac_steps
    return config


def flatten(document: Any, prefix: str = "") -> dict[str, Any]:
    """A nested settings document as ``{dotted.key: value}``, the keys ``--set`` takes."""
    if isinstance(document, dict):
        flat = {}
        for key, value in document.items():
            flat |= flatten(value, f"{prefix}{key}.")
        return flat
    return {prefix[:-1]: document}


def field_defaults() -> dict[str, Any]:
    """Every setting of ``PipelineConfig`` at its dataclass field's default (for a field without
    one, such as the schedule, those of its own fields that have one), flattened: what a setting
    newer than a saved run was when it ran (its code had no such option)."""

    def defaults(cls: type) -> dict[str, Any]:
        types = typing.get_type_hints(cls)
        values = {}
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING:
                values[f.name] = f.default
            elif f.default_factory is not dataclasses.MISSING:
                value = f.default_factory()
                values[f.name] = (
                    dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value
                )
            elif dataclasses.is_dataclass(types[f.name]):
                values[f.name] = defaults(types[f.name])
        return values

    return flatten(defaults(PipelineConfig))


def setting_differences(saved: dict[str, Any], config: PipelineConfig) -> list[str]:
    """The settings in which ``config`` differs from a run's saved ``config.json``, as
    ``key: saved -> now`` (a setting the run's code did not have counts as its field default;
    one this code does not have is a difference; the demonstrations' path, which names the
    checkout, is left out)."""
    now = flatten(dataclasses.asdict(config))
    then = {**{k: v for k, v in field_defaults().items() if k in now}, **flatten(saved)}

    def plain(value: Any) -> Any:
        return list(value) if isinstance(value, tuple) else value

    def shown(flat: dict[str, Any], key: str) -> str:
        return json.dumps(plain(flat[key])) if key in flat else "(no such setting)"

    return [
        f"{key}: {shown(then, key)} -> {shown(now, key)}"
        for key in sorted(set(now) | set(then))
        if key != "demos"
        and (key not in now or key not in then or plain(then[key]) != plain(now[key]))
    ]


def config_from_json(document: dict[str, Any]) -> PipelineConfig:
    """A saved ``config.json``; ``ConfigError`` if it is not one this version can run."""
    try:
        return from_dict(PipelineConfig, document)
    except (TypeError, KeyError, ValueError, AttributeError) as error:
        raise ConfigError(f"not a run configuration of this version ({error})") from None


def complete_config(config: PipelineConfig) -> PipelineConfig:
    """The learner's iterations and SAC steps from the schedule; then every setting checked
    (``check_config``). What a run folder's ``config.json`` holds."""
    config.learner.iterations = config.schedule.irl_iterations
    config.learner.sac_steps = config.schedule.sac_steps
    check_config(config)
    return config


def check_config(config: PipelineConfig) -> None:
    """Refuse, before any work, a configuration the run would fail on later (``ConfigError``):
    environments that cannot be made, seeds, schedule, read-outs, every learner and SAC setting
    in its range, observation entries that exist in the environments the reward reads."""
    if error := type_error(config):
        raise ConfigError(error)
    if config.kind not in KINDS:
        raise ConfigError(f"kind={config.kind!r}: one of {', '.join(KINDS)}")
    shapes = {role: env_shape(getattr(config, role)) for role in ("src", "dst")}
    if config.kind == "data_transfer" and envs.resolve_env_id(config.src) == envs.resolve_env_id(
        config.dst
    ):
        raise ConfigError("data transfer needs different source and destination environments")
    seeds = config.seeds
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ConfigError(f"seeds {seeds}: distinct integers of at least 0, each once")
    if config.budget not in BUDGETS:
        raise ConfigError(f"budget {config.budget!r}: one of {', '.join(BUDGETS)}")
    for item in dataclasses.fields(config.schedule):
        if getattr(config.schedule, item.name) < 1:
            raise ConfigError(
                f"schedule.{item.name}={getattr(config.schedule, item.name)}: at least 1"
            )
    if config.demo_episodes is not None and config.demo_episodes < 1:
        raise ConfigError(f"demo_episodes={config.demo_episodes}: at least 1")
    if config.threads < 1:
        raise ConfigError(f"threads={config.threads}: at least 1")
    if config.restarts < 1:
        raise ConfigError(f"restarts={config.restarts}: at least 1")
    method = learner(config.method)  # ConfigError for an unknown one
    if not config.reward:
        if config.kind == "reward_transfer" and not method.learns_reward:
            raise ConfigError(
                f"method {config.method} learns no reward: it runs in data transfer only"
            )
        learner_env = "src" if config.kind == "reward_transfer" else "dst"
        obs_dim, horizon = shapes[learner_env]
        method.check_config(config.learner, obs_dim, horizon)
        indices, dst_obs = config.learner.obs_indices, shapes["dst"][0]
        if config.kind == "reward_transfer" and indices and max(indices) >= dst_obs:
            raise ConfigError(
                f"learner.obs_indices: {config.dst} has {dst_obs} observation entries"
            )
        if config.kind == "reward_transfer" and not indices and obs_dim != dst_obs:
            raise ConfigError(
                f"the reward reads all {obs_dim} observation entries of {config.src}; {config.dst} "
                f"has {dst_obs} (set learner.obs_indices to entries both have)"
            )
        if not assets.locate(config.demos).is_file():  # a shipped file moved with its run
            raise ConfigError(f"demos {config.demos}: no such file")
    config.sac.check("sac.")
    check_readouts(config)
    from transfer.experiments.sources import check_sources  # it reads this module's checks

    check_sources(config)


def check_readouts(config: PipelineConfig) -> None:
    """``readouts``: known, each once, the oracle never the headline, and only where a reward
    transfer learns its reward."""
    given = "readouts=" + json.dumps(config.readouts)
    if not config.readouts or len(set(config.readouts)) != len(config.readouts):
        raise ConfigError(f"{given}: a non-empty list, each read-out once")
    if unknown := [r for r in config.readouts if r not in READOUTS]:
        raise ConfigError(f"{given}: {unknown[0]!r} is not one of {', '.join(READOUTS)}")
    if config.readouts[0] == "oracle":
        raise ConfigError(
            f"{given}: the oracle pick uses the true reward; it cannot be the headline"
        )
    if config.readouts != ["last"] and (config.kind != "reward_transfer" or config.reward):
        raise ConfigError(f"{given}: read-outs of a reward that a reward transfer learns only")


@functools.cache
def env_shape(name: str) -> tuple[int, int]:
    """(observation entries, episode length) of an environment, made once to be sure it can
    be: ``ConfigError`` for an unknown name or a missing dependency. Cached: every check of a
    run asks, and the answer is fixed by the environment's registration."""
    try:
        env = envs.make(name)
    except (
        envs.UnknownEnvironmentError,
        envs.UnavailableEnvironmentError,
        envs.VariantError,
    ) as error:
        raise ConfigError(str(error)) from None
    try:
        shape = env.observation_space.shape
        if shape is None or len(shape) != 1 or env.spec.max_episode_steps is None:
            raise ConfigError(f"{name}: needs flat observations and a fixed episode length")
        if not isinstance(env.action_space, gym.spaces.Box):
            raise ConfigError(f"{name}: SAC needs continuous (Box) actions")
        return int(shape[0]), int(env.spec.max_episode_steps)
    finally:
        env.close()
