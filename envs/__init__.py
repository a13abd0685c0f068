"""Gymnasium environments of the platform, registered on import.

``make("custom_ant")`` / ``make("disabled_ant")`` build the two ants (ids
``transfer/CustomAnt-v0`` and ``transfer/DisabledAnt-v0``). The built-in variants of
``envs/variants.toml`` (``make("ant_uphill")``, id ``transfer/AntUphill-v0``; ``python -m envs
--list``) are the same ``AntEnv`` on a model derived from Custom-Ant (see ``envs.variants``), so
every reward and policy of the platform applies to them unchanged; ``ANT_IDS`` holds them all.

A user's variant needs no code: a spec file's path (``make("my_variant.toml")``, ``--dst
my_variant.toml``) or ``make("custom_ant", edits=[...])`` registers it in this process under an
id derived from its edits (``transfer/HeavyTorso-0123456789-v0``: the same edits, the same id),
its MJCF generated into a temporary folder that is removed when the process ends. Any other
registered Gymnasium id is passed through, so every command of the platform also runs on e.g.
``Pendulum-v1``.

``make("maze_left")`` / ``make("maze_right")`` are the two layouts of the shifting maze
(``envs.maze``).
"""

from __future__ import annotations

import atexit
import functools
import re
import shutil
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym

from envs.variants import (
    BASE_NAME,
    Edit,
    Variant,
    VariantError,
    build_xml,
    camel,
    committed_file,
    load_family,
    load_spec,
    with_edits,
)

EPISODE_STEPS = 500
#: The shifting maze's horizon (AIRL's public code; see ``envs.maze``).
MAZE_EPISODE_STEPS = 100

#: The built-in variants of Custom-Ant by short name (Disabled-Ant first), from variants.toml.
VARIANTS: dict[str, Variant] = load_family()

#: Short names accepted everywhere a command takes an environment.
SHORT_NAMES: dict[str, str] = {
    BASE_NAME: "transfer/CustomAnt-v0",
    **{name: f"transfer/{camel(name)}-v0" for name in VARIANTS},
    "maze_left": "transfer/PointMazeLeft-v0",
    "maze_right": "transfer/PointMazeRight-v0",
}

#: What each short name is, in words (``python -m envs --list``).
DESCRIPTIONS: dict[str, str] = {
    BASE_NAME: "the source robot (assets/custom_ant.xml): four healthy legs, gear 30",
    **{name: variant.description for name, variant in VARIANTS.items()},
    "maze_left": "the shifting maze's source: a point mass, the wall's opening on the right",
    "maze_right": "the shifting maze's destination: the opening moved to the left",
}

#: Ids whose observation is the ant's 111 named entries (``envs.ant.OBSERVATION_NAMES``): the
#: two ants, the built-in variants and every variant registered since (``register_variant``).
ANT_IDS: set[str] = {SHORT_NAMES[BASE_NAME], *(SHORT_NAMES[name] for name in VARIANTS)}

#: The return that scores 0 where returns are negative (``transfer.analysis.stats``): uniform
#: random actions' mean over ``random_return``'s 100 seeded episodes. Ids not here score the
#: paper's plain ratio of returns.
SCORE_FLOORS: dict[str, float] = {
    "transfer/PointMazeLeft-v0": -45.455,
    "transfer/PointMazeRight-v0": -45.653,
}

_SPEC_ID = re.compile(r"transfer/[A-Za-z0-9]+-[0-9a-f]{10}-v0")


def _register(env_id: str, entry_point: str, **kwargs: Any) -> None:
    if env_id not in gym.registry:
        gym.register(
            id=env_id, entry_point=entry_point, max_episode_steps=EPISODE_STEPS, kwargs=kwargs
        )


for _entry_point, _env_id in (
    ("PointMazeLeftEnv", SHORT_NAMES["maze_left"]),
    ("PointMazeRightEnv", SHORT_NAMES["maze_right"]),
):
    if _env_id not in gym.registry:
        gym.register(
            id=_env_id,
            entry_point=f"envs.maze:{_entry_point}",
            max_episode_steps=MAZE_EPISODE_STEPS,
        )


_register(SHORT_NAMES["custom_ant"], "envs.ant:CustomAntEnv")
_register(SHORT_NAMES["disabled_ant"], "envs.ant:DisabledAntEnv")
for _name in VARIANTS:
    if _name != "disabled_ant":
        _register(SHORT_NAMES[_name], "envs.ant:AntEnv", xml_file=committed_file(_name))


class UnknownEnvironmentError(ValueError):
    """An environment name that is neither a short name nor a registered Gymnasium id."""


class UnavailableEnvironmentError(ValueError):
    """A registered environment that cannot be made here (a dependency is not installed)."""


def is_spec_path(name: str) -> bool:
    """Whether an environment name is a variant spec file's path (``*.toml``)."""
    return name.endswith(".toml")


def label(name: str) -> str:
    """How a folder name names an environment: a spec file by its stem, anything else as is."""
    return Path(name).stem if is_spec_path(name) else name


@functools.cache
def _variant_folder() -> Path:
    folder = Path(tempfile.mkdtemp(prefix="transfer-variants-"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


def register_variant(variant: Variant) -> str:
    """Register a user's variant in this process (once) and return its id, derived from its
    edits: ``transfer/<CamelName>-<hash>-v0``. ``VariantError`` if it cannot be built."""
    env_id = f"transfer/{camel(variant.model_name)}-{variant.digest}-v0"
    if env_id not in gym.registry:
        text = build_xml(variant, generator=f"envs.register_variant from {variant.source}")
        path = _variant_folder() / f"{env_id.split('/')[1]}.xml"
        path.write_text(text)
        _register(env_id, "envs.ant:AntEnv", xml_file=str(path))
    ANT_IDS.add(env_id)
    return env_id


def resolve_env_id(name: str) -> str:
    """Map a short name, a Gymnasium id or a variant spec file's path to a registered Gymnasium
    id, or raise a clear error (``VariantError`` for a spec that cannot be built)."""
    if name in SHORT_NAMES:
        return SHORT_NAMES[name]
    if name in gym.registry:
        return name
    if is_spec_path(name):
        return register_variant(load_spec(name))
    hint = (
        " (a variant spec's id is registered only where its spec file is read: name the file)"
        if _SPEC_ID.fullmatch(name)
        else ""
    )
    valid = ", ".join(SHORT_NAMES)
    raise UnknownEnvironmentError(
        f"unknown environment {name!r}{hint}; valid names: {valid} (their ids: python -m envs "
        "--list), a variant spec file (*.toml), or any registered Gymnasium id"
    )


def _base_variant(name: str) -> Variant | None:
    """The variant more edits build on: ``None`` for Custom-Ant."""
    short = {env_id: short for short, env_id in SHORT_NAMES.items()}.get(name, name)
    if short == BASE_NAME:
        return None
    if short in VARIANTS:
        return VARIANTS[short]
    if is_spec_path(name):
        return load_spec(name)
    raise VariantError(
        f"edits apply to {BASE_NAME}, a built-in variant or a spec file, not {name!r}"
    )


def make(
    name: str, *, edits: Iterable[Mapping[str, Any] | Edit] | None = None, **kwargs: Any
) -> gym.Env:
    """``gymnasium.make`` that also accepts the short names and spec files' paths; with
    ``edits`` (edit tables as in a spec file), the variant of ``name`` they make."""
    if edits is not None:
        env_id = register_variant(with_edits(_base_variant(name), edits))
    else:
        env_id = resolve_env_id(name)
    try:
        return gym.make(env_id, **kwargs)
    except (gym.error.DependencyNotInstalled, ImportError) as error:  # a package it needs
        raise UnavailableEnvironmentError(f"{env_id} cannot be made here: {error}") from None


def score_floor(name: str) -> float:
    """The floor of ``name``'s scores (``SCORE_FLOORS``; 0 where it declares none)."""
    return SCORE_FLOORS.get(resolve_env_id(name), 0.0)


def random_return(name: str, episodes: int = 100, seed: int = 0) -> float:
    """Mean true return of uniform random actions over ``episodes`` episodes, episode k reset
    and its actions drawn with seed ``seed + k``."""
    env = make(name)
    total = 0.0
    for k in range(episodes):
        env.reset(seed=seed + k)
        env.action_space.seed(seed + k)
        done = False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(reward)
            done = terminated or truncated
    env.close()
    return total / episodes


__all__ = [
    "ANT_IDS",
    "DESCRIPTIONS",
    "EPISODE_STEPS",
    "MAZE_EPISODE_STEPS",
    "SCORE_FLOORS",
    "SHORT_NAMES",
    "VARIANTS",
    "UnavailableEnvironmentError",
    "UnknownEnvironmentError",
    "VariantError",
    "is_spec_path",
    "label",
    "make",
    "random_return",
    "register_variant",
    "resolve_env_id",
    "score_floor",
]
