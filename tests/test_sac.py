"""SAC: gradients against autograd, learning Pendulum, populations, save/load/continue."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rewards import storage
from rewards.nets import mlp
from transfer.common.rollouts import evaluate
from transfer.rl import native
from transfer.rl.buffers import ReplayBuffer
from transfer.rl.optim import FlatAdam
from transfer.rl.policy import Policy, squash
from transfer.rl.sac import RELABEL_BLOCK, SAC, SACConfig


def small_config(**overrides) -> SACConfig:
    return SACConfig(
        **{
            "learning_starts": 200,
            "buffer_size": 5_000,
            "batch_size": 64,
            "compile": False,
            **overrides,
        }
    )


def autograd_gradient(agent: SAC, batch, rewards, next_noise, noise) -> torch.Tensor:
    """The three SAC losses written plainly with autograd, as a reference."""
    n, b = agent.n, rewards.shape[1]
    params = agent.params.detach().clone().requires_grad_(True)
    actor_p, critic_p, log_alpha = params.split(
        [agent.actor.flat.numel(), agent.critic.flat.numel(), n]
    )
    actor = agent.actor.layers(actor_p.view(n, -1))
    critic = agent.critic.layers(critic_p.view(2 * n, -1))
    frozen_critic = agent.critic.layers(critic_p.detach().view(2 * n, -1))

    def q(layers, obs, act):
        x = torch.cat((obs, act), -1)
        return mlp(layers, torch.cat((x, x))).view(2, n, b)

    alpha = log_alpha.detach().exp()[:, None]
    with torch.no_grad():
        nxt = squash(*mlp(actor, batch.next_observations).chunk(2, -1), next_noise)
        q_next = q(agent.critic_target.views, batch.next_observations, nxt.action).amin(0)
        target = rewards + agent.config.gamma * (1 - batch.terminated) * (
            q_next - alpha * nxt.log_prob
        )
    critic_loss = 0.5 * (q(critic, batch.observations, batch.actions) - target).square().mean(
        -1
    ).sum(0)
    pi = squash(*mlp(actor, batch.observations).chunk(2, -1), noise)
    actor_loss = (
        alpha * pi.log_prob - q(frozen_critic, batch.observations, pi.action).amin(0)
    ).mean(-1)
    alpha_loss = -log_alpha * (pi.log_prob.detach() + agent.target_entropy).mean(-1)
    (critic_loss + actor_loss + alpha_loss).sum().backward()
    return params.grad


@pytest.mark.parametrize("members", [1, 3])
def test_hand_written_gradients_match_autograd(members: int) -> None:
    agent = SAC("Pendulum-v1", list(range(members)), small_config(learning_starts=0))
    agent.learn(300)  # trained a little, so that no gradient is trivially zero
    batch = agent.buffer.sample(64, agent.torch_gens)
    rewards = torch.randn(members, 64)
    next_noise, noise = agent.noise(64)
    agent.compute_gradients(batch, rewards, next_noise, noise)
    expected = autograd_gradient(agent, batch, rewards, next_noise, noise)
    assert expected.abs().max() > 0
    torch.testing.assert_close(agent.grad, expected, rtol=1e-4, atol=1e-5)


def test_flat_adam_matches_torch_adam() -> None:
    torch.manual_seed(0)
    start = torch.randn(50)
    ours = FlatAdam(start.clone(), [(50, 0.01)])
    reference_param = start.clone().requires_grad_(True)
    reference = torch.optim.Adam([reference_param], lr=0.01)
    for _ in range(20):
        grad = torch.randn(50)
        ours.step(grad)
        reference_param.grad = grad.clone()
        reference.step()
    torch.testing.assert_close(ours.params, reference_param.detach())


@pytest.mark.parametrize("compile", [False, True])
def test_sac_learns_pendulum(compile: bool) -> None:
    torch.set_num_threads(1)
    agent = SAC(
        "Pendulum-v1", [0], SACConfig(learning_starts=1_000, buffer_size=10_000, compile=compile)
    )
    agent.learn(6_000)
    returns = evaluate(agent.policy(0), "Pendulum-v1", episodes=10, seed=100)
    assert returns.mean() >= -300, returns


def test_population_members_are_reproducible_from_their_own_seed() -> None:
    pair = SAC("Pendulum-v1", [0, 1], small_config()).learn(600)
    again = SAC("Pendulum-v1", [0, 1], small_config()).learn(600)
    other_partner = SAC("Pendulum-v1", [7, 1], small_config()).learn(600)
    torch.testing.assert_close(pair.params, again.params, rtol=0, atol=0)
    # Member 1 does not depend on who else is in the population, bit for bit.
    for a, b in (
        (pair.actor.flat[1], other_partner.actor.flat[1]),
        (pair.critic.flat[[1, 3]], other_partner.critic.flat[[1, 3]]),
    ):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    np.testing.assert_array_equal(pair.buffer.observations[1], other_partner.buffer.observations[1])
    assert not torch.allclose(pair.actor.flat[0], pair.actor.flat[1])


@pytest.mark.parametrize("compile", [False, True])
def test_population_member_matches_the_same_seed_trained_alone(compile: bool) -> None:
    """Alone, the products have other shapes and round differently; over a few updates the
    learners agree to rounding (training later amplifies such differences chaotically)."""
    pair = SAC("Pendulum-v1", [0, 1], small_config(compile=compile)).learn(250)
    alone = SAC("Pendulum-v1", [1], small_config(compile=compile)).learn(250)
    assert pair.updates == alone.updates == 50
    torch.testing.assert_close(pair.actor.flat[1], alone.actor.flat[0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(pair.critic.flat[[1, 3]], alone.critic.flat, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(
        pair.buffer.observations[1, :250], alone.buffer.observations[0, :250], atol=1e-4
    )


@pytest.mark.parametrize("compile", [False, True])
def test_save_load_continue_equals_never_stopping(tmp_path, compile: bool) -> None:
    agent = SAC("Pendulum-v1", [3, 4], small_config(compile=compile)).learn(400)  # 2 episodes
    agent.save(tmp_path / "ckpt")
    agent.learn(300)
    resumed = SAC.load(tmp_path / "ckpt").learn(300)
    assert resumed.steps == agent.steps == 700 and resumed.updates == agent.updates
    torch.testing.assert_close(resumed.params, agent.params, rtol=0, atol=0)
    torch.testing.assert_close(resumed.critic_target.flat, agent.critic_target.flat, rtol=0, atol=0)
    np.testing.assert_array_equal(resumed.buffer.rewards[:, :700], agent.buffer.rewards[:, :700])


def test_a_checkpoint_whose_replay_buffer_is_gone_is_refused_unless_only_policies_are_wanted(
    tmp_path,
) -> None:
    agent = SAC("Pendulum-v1", [0], small_config()).learn(250)
    agent.save(tmp_path / "ckpt")
    (tmp_path / "ckpt" / "replay_buffer.safetensors").unlink()
    with pytest.raises(storage.CorruptFileError, match=r"replay_buffer\.safetensors: missing"):
        SAC.load(tmp_path / "ckpt")
    policy = SAC.load(tmp_path / "ckpt", buffer=False).policy(0)
    assert torch.equal(policy.weights[0], agent.policy(0).weights[0])


def test_tampered_checkpoint_is_refused(tmp_path) -> None:
    agent = SAC("Pendulum-v1", [0], small_config()).learn(250)
    agent.save(tmp_path / "ckpt", with_buffer=False)
    path = tmp_path / "ckpt" / "sac.safetensors"
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(storage.CorruptFileError, match="sha256"):
        SAC.load(tmp_path / "ckpt")


def test_a_learned_reward_labels_each_stored_transition_once_per_learn_call() -> None:
    agent = SAC("Pendulum-v1", [0, 1], small_config())
    agent.buffer.learned[:] = (
        np.nan
    )  # a transition drawn before it is relabelled poisons the update
    calls = []

    def reward_fn(batch):
        calls.append(tuple(batch.observations.shape))
        return torch.full(batch.rewards.shape, 60.0)

    agent.learn(260, reward_fn=reward_fn)
    # the buffer was empty: new transitions in blocks of RELABEL_BLOCK (the first when it is all
    # there is), the rest when the call ends
    assert calls == [(2, 1, 3)] + [(2, RELABEL_BLOCK, 3)] * 4 + [(2, 3, 3)] and agent.updates == 60
    assert (agent.buffer.learned[:, :260] == 60).all() and (agent.buffer.rewards[:, :260] < 0).all()
    assert torch.isfinite(agent.params).all()  # no update drew a slot before its block was done
    # A constant reward c gives soft Q-values near c / (1 - gamma) minus entropy terms:
    # with rewards of 60 the critics' values are far above the environment's (negative) returns.
    batch = agent.buffer.sample(64, agent.torch_gens)
    x = torch.cat((batch.observations, batch.actions), -1)
    assert mlp(agent.critic.views, torch.cat((x, x))).mean() > 0
    # The next call's reward relabels everything stored, in one batch, before the first update.
    calls.clear()
    agent.learn(
        2, reward_fn=lambda b: calls.append(b.observations.shape[1]) or -b.observations[..., 0]
    )
    assert calls == [260, 2]
    np.testing.assert_array_equal(
        agent.buffer.learned[:, :262], -agent.buffer.observations[:, :262, 0]
    )


def test_draws_leave_out_the_newest_transitions_across_the_wrap() -> None:
    buffer = ReplayBuffer(1, 10, 1, 1)
    for i in range(13):  # wrapped: slots 0-2 hold the newest three, slot 3 the oldest
        buffer.add(np.full((1, 1), i), np.zeros((1, 1)), np.zeros(1), np.zeros((1, 1)), np.zeros(1))
    generator = torch.Generator().manual_seed(0)
    drawn = buffer.sample_index(5_000, [generator], newest_left_out=3)
    assert set(drawn.flatten().tolist()) == set(range(3, 10))
    assert set(buffer.sample_index(5_000, [generator]).flatten().tolist()) == set(range(10))
    seen = []
    buffer.relabel_newest(lambda b: seen.append(b.observations.flatten().tolist()) or b.rewards, 4)
    assert seen == [[9.0], [10.0, 11.0, 12.0]]  # one call per contiguous run, oldest first


def test_policy_file_round_trip_acts_like_the_agent(tmp_path) -> None:
    agent = SAC("Pendulum-v1", [0], small_config()).learn(300)
    agent.policy(0).save(tmp_path / "policy")
    policy = Policy.load(tmp_path / "policy")
    obs = np.random.default_rng(0).standard_normal((5, 3))
    expected = agent.act(obs[:1], deterministic=True)[0] * agent.action_scale + agent.action_bias
    np.testing.assert_allclose(policy(obs[0]), expected, rtol=1e-5, atol=1e-6)
    assert policy(obs).shape == (5, 1)


@pytest.mark.parametrize(
    ("members", "given_rewards", "threads", "env", "hidden", "batch"),
    [
        (1, False, 1, "Pendulum-v1", (64, 64), 64),
        (2, True, 1, "Pendulum-v1", (64, 64), 64),
        (3, False, 2, "Pendulum-v1", (64, 64), 64),
        (1, False, 1, "custom_ant", (64, 64), 256),  # the ants' shapes
        (2, True, 1, "custom_ant", (37, 20, 9), 53),  # no size a multiple of a vector or a tile
    ],
)
def test_native_update_equals_the_torch_one(
    members: int, given_rewards: bool, threads: int, env: str, hidden: tuple, batch: int
) -> None:
    """One update from the same state by the C++ kernel and by torch ops: gradients, Adam
    moments, parameters, targets and losses agree to rounding, at the ants' shapes and at sizes
    that leave every product's tiles a remainder; with two threads the kernel computes the
    members on parallel threads."""
    torch.set_num_threads(threads)
    config = small_config(learning_starts=0, compile=True, hidden=hidden, batch_size=batch)
    agent = SAC(env, list(range(members)), config)
    agent.learn(100)
    assert agent._step == agent._native_step, "the C++ kernel fell back to eager"
    opt = agent.optimizer
    state = (agent.params, agent.critic_target.flat, opt.exp_avg, opt.exp_avg_sq, opt.step_count)
    start = [t.clone() for t in state]
    updates = 3
    index = torch.stack(
        [agent.buffer.sample_index(batch, agent.torch_gens) for _ in range(updates)]
    )
    noise = torch.stack([agent.noise(batch) for _ in range(updates)])
    rewards = torch.randn(updates, members, batch) if given_rewards else None

    def one_at_a_time(index, rewards, noise):
        for u in range(updates):
            metrics = agent._native_step(
                index[u : u + 1], None if rewards is None else rewards[u : u + 1], noise[u : u + 1]
            )
        return metrics

    results = []
    for step in (agent._native_step, one_at_a_time, agent._torch_step):
        for tensor, value in zip(state, start, strict=True):
            tensor.copy_(value)
        metrics = step(index, rewards, noise)
        results.append(([t.clone() for t in (*state, agent.grad)], metrics))
    (native, native_metrics), (single, single_metrics), (eager, eager_metrics) = results
    assert opt.steps == int(start[-1]) + updates and not torch.equal(native[0], start[0])
    for a, b, c in zip(native, single, eager, strict=True):
        assert torch.equal(a, b), "a block of updates in one call differs from one at a time"
        torch.testing.assert_close(a, c, rtol=1e-4, atol=1e-6)
    for key, value in eager_metrics.items():
        assert torch.equal(native_metrics[key], single_metrics[key])
        torch.testing.assert_close(native_metrics[key], value, rtol=1e-4, atol=1e-5)
    torch.set_num_threads(1)


@pytest.mark.parametrize("compile", [True, False])
def test_count_updates_in_one_call_equal_as_many_calls_of_one(compile: bool) -> None:
    """``SAC.update(count=U)`` draws every minibatch and noise as U calls of one, in the same
    order from each learner's own stream, so the two leave the same parameters, optimizer
    state, targets and random streams, bit for bit."""
    config = small_config(learning_starts=0, compile=compile)
    agents = [SAC("Pendulum-v1", [0, 1], config).learn(100) for _ in range(2)]
    block = agents[0].update(learned=False, count=5)
    for _ in range(5):
        single = agents[1].update(learned=False)
    assert agents[0].updates == agents[1].updates == 105
    for a, b in zip(agents[0].state()[0].values(), agents[1].state()[0].values(), strict=True):
        assert torch.equal(a, b)
    for key in block:
        assert torch.equal(block[key], single[key])
    assert torch.equal(agents[0].noise(8), agents[1].noise(8))  # the streams stand level


def test_the_kernel_refuses_inputs_it_would_misread() -> None:
    agent = SAC("Pendulum-v1", [0, 1], small_config(learning_starts=0, compile=True)).learn(100)
    index, noise = agent.buffer.sample_index(64, agent.torch_gens)[None], agent.noise(64)[None]
    params = agent.params.clone()
    bad = [
        (index.int(), None, noise, "index must be"),
        (index[:, :, :32], None, noise, "index must be"),
        (index[0], None, noise, "index must be"),
        (index[:0], None, noise[:0], "at least one update"),
        (index + agent.buffer.size, None, noise, "outside the 100 stored"),
        (index, None, noise.double(), "noise"),
        (torch.cat([index, index]), None, noise, "noise"),
        (index, torch.zeros(1, 2, 64, dtype=torch.float64), noise, "rewards"),
        (index, torch.zeros(1, 2, 32), noise, "rewards"),
    ]
    for args in bad:
        with pytest.raises(ValueError, match=args[-1]):
            agent._native_step(*args[:3])
    torch.testing.assert_close(agent.params, params, rtol=0, atol=0)  # nothing was written


def refuse_to_load(path: str) -> None:
    raise OSError(f"{path}: undefined symbol: sgemm_")


@pytest.mark.parametrize("broken", ["no compiler", "library does not load"])
def test_without_the_kernel_sac_falls_back_to_eager(tmp_path, monkeypatch, broken: str) -> None:
    monkeypatch.setenv("TRANSFER_CACHE", str(tmp_path))
    if broken == "no compiler":
        monkeypatch.setenv("CXX", "no-such-compiler")
    else:
        monkeypatch.setattr(native.ctypes, "CDLL", refuse_to_load)
    native.load.cache_clear()
    agent = SAC("Pendulum-v1", [0], small_config(learning_starts=0, compile=True))
    message = "no C\\+\\+ compiler" if broken == "no compiler" else "undefined symbol"
    with pytest.warns(UserWarning, match=message):
        agent.learn(10)
    assert agent._step == agent._torch_step and agent.updates == 10
    native.load.cache_clear()


def test_torch_compiled_gradients_equal_the_eager_ones(recwarn) -> None:
    """The torch.compile path (what a GPU runs), compiled here on the CPU."""
    agent = SAC("Pendulum-v1", [0, 1], small_config(learning_starts=0)).learn(100)
    batch = agent.buffer.sample(64, agent.torch_gens)
    rewards, (next_noise, noise) = torch.randn(2, 64), agent.noise(64)
    agent._compiled_gradients(batch, rewards, next_noise, noise)
    assert not [w for w in recwarn if "torch.compile failed" in str(w.message)]
    compiled = agent.grad.clone()
    agent.compute_gradients(batch, rewards, next_noise, noise)
    torch.testing.assert_close(compiled, agent.grad, rtol=1e-4, atol=1e-6)


def test_update_every_takes_its_steps_first_then_their_updates_in_one_block() -> None:
    config = small_config(learning_starts=3, update_every=5, compile=True)
    agent, by_hand = (SAC("Pendulum-v1", [0, 1], config) for _ in range(2))
    agent.learn(4)
    assert agent.updates == 0  # steps 1-4: no block is due yet
    agent.learn(6)
    assert agent.updates == 10  # blocks after steps 5 and 10
    for steps in (5, 5):
        for _ in range(steps):
            by_hand.step_envs(random=by_hand.steps < config.learning_starts)
        by_hand.update(count=steps)
    for a, b in zip(agent.state()[0].values(), by_hand.state()[0].values(), strict=True):
        assert torch.equal(a, b)
