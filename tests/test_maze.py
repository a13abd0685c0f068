"""The shifting maze (envs.maze): two layouts that differ only in the wall, its reward, its
horizon, and the shipped source expert."""

from __future__ import annotations

import hashlib
import json
import xml.etree.ElementTree as ET

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import assets
import envs
from envs.maze import CTRL_COST_WEIGHT, GOAL, START, WALL, state_reward
from transfer.common.rollouts import EXPERT_FINAL_SEED, Demonstrations

LAYOUTS = ("maze_left", "maze_right")
EXPERT = assets.path("experts/maze_left")
#: Within this distance of the goal counts as reached (the mass's radius is 0.03).
REACHED = 0.05
#: The two ways round the wall, as waypoints ending at the goal: hugging the right border
#: (open in the source) and the left one (open in the destination).
ROUTES = {
    "right": [np.array([0.5, 0.2]), np.array([0.5, 0.4]), GOAL],
    "left": [np.array([0.05, 0.2]), np.array([0.05, 0.4]), GOAL],
}


def drive(name: str, waypoints: list[np.ndarray], seed: int = 0) -> tuple[float, np.ndarray]:
    """A scripted controller that pushes towards each waypoint in turn (a damped proportional
    law); returns its true return and its positions over one episode."""
    env = envs.make(name)
    obs, _ = env.reset(seed=seed)
    k, total, positions, done = 0, 0.0, [obs[:2]], False
    while not done:
        if k < len(waypoints) - 1 and np.linalg.norm(obs[:2] - waypoints[k]) < REACHED:
            k += 1
        action = np.clip(10.0 * (waypoints[k] - obs[:2]) - 0.5 * obs[2:], -1.0, 1.0)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += reward
        positions.append(obs[:2])
        done = terminated or truncated
    return total, np.array(positions)


def elements(name: str) -> list[tuple[str, dict[str, str]]]:
    """The MJCF file's elements in document order, as (tag, attributes); comments left out."""
    return [(e.tag, dict(e.attrib)) for e in ET.parse(assets.path(name)).getroot().iter()]


def test_both_layouts_have_the_same_spaces_horizon_start_and_goal() -> None:
    made = {name: envs.make(name) for name in LAYOUTS}
    for name, env in made.items():
        assert env.spec.id == envs.SHORT_NAMES[name]
        assert env.spec.max_episode_steps == envs.MAZE_EPISODE_STEPS == 100
        assert env.observation_space.shape == (4,)
        assert isinstance(env.action_space, gym.spaces.Box) and env.action_space.shape == (2,)
        np.testing.assert_array_equal(env.action_space.low, -1)
        np.testing.assert_array_equal(env.action_space.high, 1)
    left, right = made.values()
    assert left.observation_space == right.observation_space
    assert left.action_space == right.action_space
    first = [env.reset(seed=7)[0] for env in made.values()]
    np.testing.assert_array_equal(first[0], first[1])  # same reset distribution and seed
    np.testing.assert_array_equal(first[0][:2], START)  # at the start, nearly at rest
    assert np.abs(first[0][2:]).max() <= 0.01


def test_an_episode_is_truncated_at_100_steps_and_never_terminated() -> None:
    env = envs.make("maze_left")
    env.reset(seed=0)
    for step in range(1, 101):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated
        assert truncated == (step == 100)


@pytest.mark.parametrize("name", LAYOUTS)
def test_the_reward_is_minus_the_distance_to_the_goal_before_the_step_and_a_small_control_cost(
    name: str,
) -> None:
    env = envs.make(name)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(100):
        action = rng.uniform(-1, 1, size=2)
        distance = np.linalg.norm(obs[:2] - GOAL)
        next_obs, reward, *_, info = env.step(action)
        expected = -distance - CTRL_COST_WEIGHT * action @ action
        assert reward == pytest.approx(expected, abs=1e-12)
        assert state_reward(obs) == pytest.approx(-distance, abs=1e-12)
        assert info["reward_dist"] + info["reward_ctrl"] == pytest.approx(reward, abs=1e-12)
        assert info["distance"] == pytest.approx(np.linalg.norm(next_obs[:2] - GOAL), abs=1e-12)
        obs = next_obs
    assert CTRL_COST_WEIGHT == 1e-3


def test_the_observation_is_the_masss_position_and_velocity() -> None:
    env = envs.make("maze_right")
    maze = env.unwrapped
    env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(np.array([0.7, 0.4]))  # up and to the right, clear of every wall
    mujoco.mj_forward(maze.model, maze.data)  # body positions of the current state
    np.testing.assert_allclose(obs[:2], maze.data.body("particle").xpos[:2], atol=1e-12)
    np.testing.assert_array_equal(obs[2:], maze.data.qvel)
    assert obs[2] > obs[3] > 0  # moving the way it is pushed


def test_the_two_models_differ_only_in_the_walls_position() -> None:
    left, right = elements("maze_left.xml"), elements("maze_right.xml")
    assert [tag for tag, _ in left] == [tag for tag, _ in right]
    differences = [(a, b) for a, b in zip(left, right, strict=True) if a != b]
    assert len(differences) == 1
    (tag, wall_left), (_, wall_right) = differences[0]
    assert tag == "geom" and wall_left["name"] == wall_right["name"] == WALL
    assert {k for k in wall_left if wall_left[k] != wall_right[k]} == {"fromto"}
    # compiled: every geom but the wall in the same place, the wall elsewhere
    models = [mujoco.MjModel.from_xml_path(str(assets.path(f"{n}.xml"))) for n in LAYOUTS]
    wall = models[0].geom(WALL).id
    others = np.arange(models[0].ngeom) != wall
    for field in ("geom_pos", "geom_size", "geom_quat", "geom_contype", "geom_conaffinity"):
        a, b = (getattr(m, field) for m in models)
        np.testing.assert_array_equal(a[others], b[others], err_msg=field)
    assert not np.allclose(models[0].geom_pos[wall], models[1].geom_pos[wall])


@pytest.mark.parametrize(("route", "open_in"), [("right", "maze_left"), ("left", "maze_right")])
def test_a_path_round_one_side_reaches_the_goal_in_one_layout_and_hits_the_wall_in_the_other(
    route: str, open_in: str
) -> None:
    closed_in = next(name for name in LAYOUTS if name != open_in)
    opened, passed = drive(open_in, ROUTES[route])
    closed, blocked = drive(closed_in, ROUTES[route])
    assert np.linalg.norm(passed[-1] - GOAL) < REACHED
    assert np.linalg.norm(blocked[-1] - GOAL) > 0.25
    assert blocked[:, 1].max() < 0.3  # never past the wall's line
    assert opened > closed + 20


@pytest.mark.parametrize("name", LAYOUTS)
def test_the_straight_line_to_the_goal_is_blocked_in_both_layouts(name: str) -> None:
    _, positions = drive(name, [GOAL])
    assert positions[:, 1].max() < 0.3
    assert np.linalg.norm(positions[-1] - GOAL) > 0.2


def test_the_shipped_expert_demonstrations_load_and_reach_the_goal() -> None:
    provenance = json.loads((EXPERT / "provenance.json").read_text())
    demos = Demonstrations.load(EXPERT / "demos.safetensors")
    assert demos.env_id == provenance["env_id"] == envs.SHORT_NAMES["maze_left"]
    assert demos.observations.shape == (20, 100, 4) and demos.actions.shape == (20, 100, 2)
    final = np.linalg.norm(demos.next_observations[:, -1, :2] - GOAL, axis=-1)
    assert final.max() < REACHED
    # the stored rewards are the true reward of the stored states and actions
    actions = demos.actions.astype(np.float64)
    expected = state_reward(demos.observations) - CTRL_COST_WEIGHT * (actions**2).sum(-1)
    np.testing.assert_allclose(demos.rewards, expected, atol=1e-5)
    assert demos.returns.mean() == pytest.approx(provenance["demos"]["return_mean"], rel=1e-6)
    assert demos.returns.mean() > -6  # a random policy scores about -40, one under the wall -26


def test_the_shipped_expert_reaches_the_goal_in_the_source_and_hits_the_wall_in_the_destination() -> (
    None
):
    from transfer.rl.policy import Policy

    policy = Policy.load(EXPERT / "policy")
    final = {}
    for name in LAYOUTS:
        env = envs.make(name)
        obs, _ = env.reset(seed=EXPERT_FINAL_SEED)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            done = terminated or truncated
        final[name] = (info["distance"], obs[1])
    assert final["maze_left"][0] < REACHED
    assert final["maze_right"][0] > 0.25 and final["maze_right"][1] < 0.3  # below the wall


def test_the_shipped_expert_files_match_their_sha256_in_provenance() -> None:
    provenance = json.loads((EXPERT / "provenance.json").read_text())
    files = provenance["files"]
    assert set(files) == {p.name for p in EXPERT.iterdir()} - {"provenance.json"}
    for name, sha in files.items():
        assert hashlib.sha256((EXPERT / name).read_bytes()).hexdigest() == sha, name
    assert files["demos.safetensors"] == provenance["demos"]["sha256"]
    policy_meta = json.loads((EXPERT / "policy.json").read_text())
    assert policy_meta["sha256"] == files["policy.safetensors"]
    assert sum((EXPERT / name).stat().st_size for name in files) < 200_000  # small to ship


def test_a_maze_reward_transfer_reads_every_observation_entry_and_is_not_held_to_the_ants_table() -> (
    None
):
    from transfer.experiments import report
    from transfer.experiments.config import complete_config, default_config

    config = complete_config(
        default_config(
            "reward_transfer",
            "smoke",
            src="maze_left",
            dst="maze_right",
            demos=str(EXPERT / "demos.safetensors"),
        )
    )
    assert config.learner.obs_indices is None and config.learner.reward_inputs == "state"
    assert report.reward_features(config.learner.obs_indices, 4) == "all 4 observation entries"
    assert not report.is_paper_pair(config)
    assert "Custom-Ant -> Disabled-Ant only" in report.paper_budget_note(config)


def test_reward_heatmaps_of_maze_demonstrations_draw_the_mazes_true_reward() -> None:
    import envs.ant
    import envs.maze
    from transfer.heatmap import true_state_reward

    for name in LAYOUTS:
        assert true_state_reward(envs.SHORT_NAMES[name]) is envs.maze.state_reward
    assert true_state_reward(envs.SHORT_NAMES["custom_ant"]) is envs.ant.state_reward


@pytest.mark.parametrize("layout", LAYOUTS)
def test_each_layouts_score_floor_is_what_random_actions_return_there(layout: str) -> None:
    floor = envs.score_floor(layout)
    assert floor < -40  # the maze's returns are negative: a plain ratio would read inverted
    assert envs.random_return(layout) == pytest.approx(floor, abs=1e-3)


def test_above_the_floor_a_better_return_scores_higher_even_when_returns_are_negative() -> None:
    from transfer.analysis.stats import ratio_summary

    floor = envs.score_floor("maze_right")
    truth = [-7.0, -6.0, -8.0]
    near, far = (
        ratio_summary([0, 1, 2], [-10.0] * 3, truth, floor=floor),
        ratio_summary([0, 1, 2], [-40.0] * 3, truth, floor=floor),
    )
    assert near.ratio > far.ratio > 0
    assert ratio_summary([0, 1, 2], truth, truth, floor=floor).ratio == pytest.approx(1.0)
    assert near.method == [-10.0] * 3 and near.floor == floor  # returns kept as measured
    assert envs.score_floor("disabled_ant") == 0.0  # the ants keep the paper's plain ratio


def test_the_source_agents_fraction_of_the_expert_is_taken_above_the_floor_too() -> None:
    from transfer.experiments.report import source_note

    floor = envs.score_floor("maze_left")
    source = {"env": envs.SHORT_NAMES["maze_left"], "expert_return": -4.3}
    source["final"] = {"deterministic": [-10.0, -4.3]}
    note = source_note(source, "ML-IRL", [0, 1])
    below = (-10.0 - floor) / (-4.3 - floor)
    assert f"per seed 0 {below:.2f}, 1 1.00" in note and below < 1  # a worse agent is below 1
