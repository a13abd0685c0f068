"""Where a learned reward goes wrong: the state entries that drive its disagreement with the truth.

``python -m transfer.inspect RUN_DIR`` plays the final destination policies of a finished
transfer run (SAC on the learned reward, SAC on the true reward, ML-IRL's agent), collects the
states they visit, and for each seed's learned reward splits its disagreement with the true
reward over the 111 named observation entries, grouped by body part and leg
(``transfer.analysis.attribution``; legs 3 and 4 are the ones Disabled-Ant cripples). Writes
``RUN_DIR/inspect.json`` and ``inspect.md``; works on the folders in ``results/`` too.

``--rrd OUT.rrd`` also writes a Rerun view of where the reward goes wrong, for one seed
(``--member``): per destination policy, its episodes on a ``step`` timeline with the learned and
the true reward (both standardized over all the states played), their disagreement and each body
part's contribution to the learned reward, and heatmaps of both rewards on the two observation
entries with the largest shares of the disagreement (of those the played states vary).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

import assets
import envs
from envs.ant import OBSERVATION_NAMES
from rewards import storage
from transfer.analysis.agreement import run_config, run_rewards, stage_policies
from transfer.analysis.attribution import (
    GROUPS,
    Attribution,
    attribute,
    clamp_markdown,
    clamp_shares,
    markdown,
    per_state,
)
from transfer.cli import ArgumentParser, UsageError, check_output_file, non_negative, positive, run
from transfer.common.rollouts import INSPECT_SEED, Demonstrations, rollout
from transfer.methods import stage_label


def run_states(
    run_dir: Path, episodes: int, seed: int, progress: bool = False
) -> dict[str, np.ndarray]:
    """States visited by each finished destination stage's final policies: label -> (S, obs)."""
    config = run_config(run_dir)
    states = {}
    for stage in tqdm(
        sorted((run_dir / "stages").glob("*")),
        desc="playing policies",
        unit="stage",
        disable=not progress,
    ):
        label = stage_label(stage.name.split("_", 1)[-1])
        if label is None or not (stage / "done.json").exists():
            continue
        policies = stage_policies(stage, config["seeds"], run_dir.parent / "baselines")
        if policies is None:
            continue
        visited = [
            obs
            for policy in policies
            for _, obs, *_ in rollout(policy, config["dst"], episodes, seed)
        ]
        states[label] = np.array(visited)
    return states


def log_view(
    path: Path,
    run_dir: Path,
    config: dict,
    net,
    attribution: Attribution,
    member: int,
    episodes: int,
    seed: int,
    reference: np.ndarray,
    everything: np.ndarray,
) -> list[str]:
    """Write the ``--rrd`` view (see the module docstring); returns the policies it shows."""
    import rerun as rr
    import rerun.blueprint as rrb

    from envs.ant import state_reward
    from transfer.recording.heatmaps import APP_ID, Slices, log_heatmaps, net_reward, views

    rec = rr.RecordingStream(
        APP_ID, recording_id=f"{run_dir.name}-inspect-seed{config['seeds'][member]}"
    )
    rec.set_log_time_enabled(False)
    tabs, shown = [], []
    for stage in sorted((run_dir / "stages").glob("*")):
        label = stage_label(stage.name.split("_", 1)[-1])
        policies = (
            stage_policies(stage, config["seeds"], run_dir.parent / "baselines") if label else None
        )
        if not policies or not (stage / "done.json").exists():
            continue
        states = np.array(
            [obs for _, obs, *_ in rollout(policies[member], config["dst"], episodes, seed)]
        )
        values = per_state(net, states, reference, scale_states=everything)
        root = f"policies/{stage.name.split('_', 1)[-1]}"
        index = [rr.TimeColumn("step", sequence=np.arange(len(states)))]

        def series(entity: str, data: np.ndarray, name: str, color, root=root, index=index) -> None:
            rec.log(f"{root}/{entity}", rr.SeriesLines(names=[name], colors=[color]), static=True)
            rec.send_columns(
                f"{root}/{entity}", indexes=index, columns=rr.Scalars.columns(scalars=data)
            )

        series("rewards/learned", values.z_learned, "learned (standardized)", (230, 159, 0))
        series("rewards/true", values.z_true, "true state reward (standardized)", (0, 114, 178))
        series("disagreement/total", values.disagreement, "learned - true", (220, 220, 220))
        for k, (group, contribution) in enumerate(values.grouped().items()):
            if np.abs(contribution).max() > 1e-9:  # parts the reward does not read stay out
                color = tuple(int(c * 255) for c in _color(k))
                series(f"disagreement/parts/{k:02d}", contribution, group, color)
        tabs.append(
            rrb.Vertical(
                rrb.TimeSeriesView(
                    origin=f"{root}/rewards", name=f"{label}: learned vs true reward"
                ),
                rrb.TimeSeriesView(
                    origin=f"{root}/disagreement",
                    name=f"{label}: disagreement and each body part's contribution",
                ),
                name=label,
            )
        )
        shown.append(label)
    order = [i for i in np.argsort(-np.abs(attribution.shares)) if everything[:, i].std() > 0][:2]
    pair = tuple(OBSERVATION_NAMES[i] for i in order)
    slices = Slices.around(everything, [pair])
    log_heatmaps(rec, slices, slices.evaluate(net_reward(net)), slices.evaluate(state_reward))
    heatmaps = rrb.Horizontal(*views(slices), name="heatmaps where they disagree")
    rec.save(path, default_blueprint=rrb.Blueprint(rrb.Tabs(*tabs, heatmaps), collapse_panels=True))
    rec.flush()
    return shown


def _color(k: int) -> tuple[float, float, float]:
    import matplotlib

    return matplotlib.colormaps["tab10"](k % 10)[:3]


def expert_states(config: dict) -> np.ndarray:
    """The run's expert states (S, obs) (the shipped expert's when the run's file is not on this
    machine); their mean is the attribution's reference state."""
    demos = Demonstrations.load(assets.locate(config["demos"]))
    episodes = config.get("demo_episodes") or demos.episodes
    return demos.observations[:episodes].reshape(-1, demos.observations.shape[-1])


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog="python -m transfer.inspect",
        description=__doc__.split("\n")[0],
        epilog="Writes RUN_DIR/inspect.json and inspect.md.",
    )
    parser.add_argument(
        "run_dir", type=Path, help="a finished transfer run (runs/... or results/...)"
    )
    parser.add_argument("--episodes", type=positive, default=2, help="episodes per policy")
    parser.add_argument(
        "--seed", type=non_negative, default=INSPECT_SEED, help="episode k is reset with SEED + k"
    )
    parser.add_argument(
        "--rrd",
        type=Path,
        default=None,
        help="also write a Rerun view of where one seed's reward goes wrong",
    )
    parser.add_argument(
        "--member", type=non_negative, default=0, help="the seed (by position) --rrd shows"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(args) -> int:
    run_dir = args.run_dir.resolve()
    if not (run_dir / "config.json").is_file():
        raise UsageError(f"{args.run_dir}: not a run folder (no config.json)")
    check_output_file(args.rrd, "--rrd", ".rrd")
    torch.set_num_threads(1)
    config = run_config(run_dir)
    if not 0 <= args.member < len(config["seeds"]):
        raise UsageError(f"--member {args.member}: the run has {len(config['seeds'])} seeds")
    if envs.make(config["dst"]).observation_space.shape != (len(OBSERVATION_NAMES),):
        raise UsageError(f"{args.run_dir}: inspect reads the ants' 111 observation entries")
    refs, nets = run_rewards(run_dir)
    reward = args.member if len(nets) > 1 else 0  # one registry reward may train every seed
    states = run_states(run_dir, args.episodes, args.seed, progress=not args.no_progress)
    if not states:
        raise UsageError(f"{args.run_dir}: no finished destination stage with policies")
    everything = np.concatenate(list(states.values()))
    expert = expert_states(config)
    reference = expert.mean(0)
    attributions = [attribute(net, everything, reference) for net in nets]
    on_clamp = [clamp_shares(net, {"the expert's (source)": expert, **states}) for net in nets]
    lines = [
        f"## Where the learned rewards disagree with the true reward in {envs.resolve_env_id(config['dst'])}",
        "",
        f"States of {', '.join(states)} ({args.episodes} episodes per policy, {len(everything)} states); "
        "each entry group's share of the disagreement d = z(learned) - z(true state reward), by gradient x input "
        "from the expert's mean state (shares sum to 1; negative: that group pulls against the disagreement).",
        "",
        markdown(refs, attributions),
        "",
        "### Where the learned rewards sit on their output clamp",
        "",
        "Shares of each set of states at the upper / lower clamp, where the reward's gradient is zero "
        "(an ML-IRL step then no longer raises it there; 0.00 / 0.00 for a reward without a clamp).",
        "",
        clamp_markdown(refs, on_clamp),
    ]
    (run_dir / "inspect.md").write_text("\n".join(lines) + "\n")
    storage.atomic_write_json(
        run_dir / "inspect.json",
        {
            "rewards": refs,
            "policies": list(states),
            "episodes": args.episodes,
            "seed": args.seed,
            "groups": [a.grouped() for a in attributions],
            "correlation": [a.correlation for a in attributions],
            "shares": [
                dict(zip(OBSERVATION_NAMES, map(float, a.shares), strict=True))
                for a in attributions
            ],
            "group_entries": GROUPS,
            "on_clamp": [
                {k: {"upper": u, "lower": lo} for k, (u, lo) in c.items()} for c in on_clamp
            ],
        },
    )
    print("\n".join(lines))
    if args.rrd is not None:
        shown = log_view(
            args.rrd,
            run_dir,
            config,
            nets[reward],
            attributions[reward],
            args.member,
            args.episodes,
            args.seed,
            reference,
            everything,
        )
        print(
            f"wrote {args.rrd}: {', '.join(shown)}, seed {config['seeds'][args.member]}; open it with `rerun {args.rrd}`"
        )
    return 0


if __name__ == "__main__":
    sys.exit(run(main, build_parser()))
