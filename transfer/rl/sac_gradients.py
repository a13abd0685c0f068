"""SAC's gradients by hand, for every learner of a population at once.

With y = r + gamma (1 - done) (min_k Qtarg_k(s', a') - alpha log pi(a'|s')), a' ~ pi(.|s'):

    L_Q     = 1/2 sum_k mean (Q_k(s, a) - y)^2            ->  dL/dQ_k = (Q_k - y) / B
    L_pi    = mean (alpha log pi(a~|s) - min_k Q_k(s, a~)),  a~ = tanh(mean + std * noise)
    L_alpha = -mean log_alpha (log pi(a~|s) + target_entropy)

The actor sees the critics before this step's update and L_pi does not move the critics. The
backward passes are written out (``FlatMLP.hidden_backward``) because at these sizes torch's
autograd and per-op overhead cost more than the arithmetic; ``sac_native.cpp`` computes the same
in C++, and the tests hold the two together.

Shapes: N learners, B the minibatch, H the first hidden width; critic rows are [critic 1 of each
learner; critic 2 of each] (2N rows), which ``side_by_side`` lays out as (N, ., 2H) so that one
product serves both critics.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from rewards.nets import matmul
from transfer.rl.buffers import Batch
from transfer.rl.policy import LOG_STD_MAX, LOG_STD_MIN, TanhGaussianSample, squash

if TYPE_CHECKING:
    from transfer.rl.sac import SAC


def side_by_side(x: torch.Tensor) -> torch.Tensor:
    """Critic rows (2N, r, c), [critic 1 of each learner; critic 2 of each], -> (N, r, 2c):
    each learner's two critics side by side, so that one product serves both."""
    two_n, rows, cols = x.shape
    return x.view(2, two_n // 2, rows, cols).permute(1, 2, 0, 3).reshape(two_n // 2, rows, 2 * cols)


def one_per_row(x: torch.Tensor) -> torch.Tensor:
    """The inverse of ``side_by_side``: (N, r, 2c) -> (2N, r, c)."""
    n, rows, cols = x.shape
    return x.view(n, rows, 2, cols // 2).permute(2, 0, 1, 3).reshape(2 * n, rows, cols // 2)


@torch.no_grad()
def sac_gradients(
    agent: SAC, batch: Batch, rewards: torch.Tensor, next_noise: torch.Tensor, noise: torch.Tensor
) -> dict[str, torch.Tensor]:
    """Write d(L_Q + L_pi + L_alpha)/d params into ``agent.grad``; return the losses (N,).

    ``next_noise`` draws a' ~ pi(.|s'), ``noise`` draws a~ ~ pi(.|s); both (N, B, act).

    First layers are where the inputs meet the weights, so they are shared: one product
    of s with [actor | critic 1 | critic 2] (the critics' observation rows), reused by the
    critics for both (s, a) and (s, a~), and one of s' with [actor | target critic 1 | 2].
    """
    n, b, od, h = agent.n, rewards.shape[1], agent.obs_dim, agent.config.hidden[0]
    alpha = agent.log_alpha.exp()[:, None]  # (N, 1)
    s, s_next, a = batch.observations, batch.next_observations, batch.actions
    actor_w, actor_b = agent.actor.views[0]
    critic_w, critic_b = (side_by_side(t) for t in agent.critic.views[0])  # (N, ., 2H)
    target_w, target_b = (side_by_side(t) for t in agent.critic_target.views[0])
    s_product = matmul(s, torch.cat((actor_w, critic_w[:, :od]), -1))  # (N, B, 3H)
    s_next_product = matmul(s_next, torch.cat((actor_w, target_w[:, :od]), -1))

    # One actor pass over [s'; s]: a' for the target, a~ for the actor loss.
    out, actor_inputs = agent.actor.hidden_forward(
        torch.cat((s_next_product[..., :h], s_product[..., :h]), 1) + actor_b
    )
    both = squash(*out.chunk(2, dim=-1), torch.cat((next_noise, noise), dim=1))
    a_next, log_prob_next = both.action[:, :b], both.log_prob[:, :b]
    pi = TanhGaussianSample(
        *(t[:, b:] for t in (both.action, both.log_prob, both.std, both.tanh_raw))
    )

    # Soft Bellman target (no gradient).
    pre = s_next_product[..., h:] + matmul(a_next, target_w[:, od:]) + target_b
    q_next, _ = agent.critic_target.hidden_forward(one_per_row(pre))
    soft_value = q_next.view(2, n, b).amin(0) - alpha * log_prob_next
    target = rewards + agent.config.gamma * (1.0 - batch.terminated) * soft_value

    # One critic pass over [(s, a); (s, a~)]: the first half trains the critics,
    # L_Q = 1/2 sum_k mean (Q_k - y)^2  ->  dL/dQ_k = (Q_k - y) / B,
    # the second half only carries L_pi = mean (alpha log pi(a~|s) - min_k Q_k(s, a~)) to a~.
    action_product = matmul(torch.cat((a, pi.action), 1), critic_w[:, od:]).view(n, 2, b, 2 * h)
    pre = (action_product + s_product[:, None, :, h:] + critic_b[:, None]).view(n, 2 * b, 2 * h)
    q, critic_inputs = agent.critic.hidden_forward(one_per_row(pre))
    q = q.view(2, n, 2 * b)
    q_data, q_pi = q[..., :b], q[..., b:]
    error = q_data - target
    critic_loss = 0.5 * error.square().mean(-1).sum(0)
    actor_loss = (alpha * pi.log_prob - q_pi.amin(0)).mean(-1)
    first_is_min = q_pi[0] <= q_pi[1]
    grad_q_pi = torch.stack((first_is_min, ~first_is_min)).to(q.dtype).mul_(-1.0 / b)
    grad_q = torch.cat((error / b, grad_q_pi), dim=-1).view(2 * n, 2 * b, 1)
    critic_grads, grad_pre = agent.critic.hidden_backward(critic_inputs, grad_q, slice(0, b))
    grad_pre = side_by_side(grad_pre)  # (N, 2B, 2H)
    grad_pre_data = grad_pre[:, :b]
    # Both critics' gradients reach a~ through their action rows, summed in one product.
    grad_action = matmul(grad_pre[:, b:], critic_w[:, od:].transpose(1, 2))

    actor_grads, grad_actor_pre = actor_backward(
        agent, [x[:, b:] for x in actor_inputs], pi, noise, grad_action, alpha
    )  # only a~ carries a gradient to the actor

    # First layers: the observation rows of the actor and of both critics in one product.
    grad_s_rows = matmul(s.transpose(1, 2), torch.cat((grad_actor_pre, grad_pre_data), -1))
    grad_critic_w = torch.cat(
        (grad_s_rows[..., h:], matmul(a.transpose(1, 2), grad_pre_data)), dim=1
    )
    return write_gradients(
        agent,
        (grad_s_rows[..., :h], grad_actor_pre, actor_grads),
        (grad_critic_w, grad_pre_data, critic_grads),
        pi.log_prob,
        critic_loss,
        actor_loss,
    )


def actor_backward(
    agent: SAC,
    actor_inputs: list[torch.Tensor],
    pi: TanhGaussianSample,
    noise: torch.Tensor,
    grad_action: torch.Tensor,
    alpha: torch.Tensor,
) -> tuple[list[torch.Tensor], torch.Tensor]:
    """L_pi = mean (alpha log pi(a~|s) - min_k Q_k(s, a~)) backpropagated from ``grad_action``
    = d(-mean min_k Q_k)/da~, (N, B, act), through a~ = tanh(mean + std * noise) into the
    actor's layers after the first (``actor_inputs``: theirs for the B states); returns their
    gradients and dL_pi/d(first pre-activation), (N, B, H). ``alpha`` (N, 1)."""
    alpha_b = (alpha / pi.action.shape[1])[..., None]
    # d log pi / du = 2 tanh(u) (the tanh correction); d a / du = 1 - a^2; du/dmean = 1.
    grad_u = alpha_b * 2.0 * pi.action + grad_action * (1.0 - pi.action.square())
    # u depends on log_std through std * noise; log pi has a direct -log_std term.
    grad_log_std = grad_u * pi.std * noise - alpha_b
    grad_raw = grad_log_std * (0.5 * (LOG_STD_MAX - LOG_STD_MIN)) * (1.0 - pi.tanh_raw.square())
    return agent.actor.hidden_backward(actor_inputs, torch.cat((grad_u, grad_raw), dim=-1))


def write_gradients(
    agent: SAC,
    actor: tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]],
    critic: tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]],
    log_prob: torch.Tensor,
    critic_loss: torch.Tensor,
    actor_loss: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """Lay the gradients out as ``agent.params`` is, into ``agent.grad``, and return the
    update's metrics (N,). ``actor`` = (first weight's (N, obs, H), first pre-activation's
    (N, rows, H), the later layers'), ``critic`` the same side by side, (N, obs + act, 2H),
    (N, rows, 2H), per row; L_alpha = -log_alpha mean (log pi(a~|s) + target entropy), from
    ``log_prob`` (N, B) of L_pi's samples."""
    entropy_gap = (log_prob + agent.target_entropy).mean(-1)
    actor_w, actor_pre, actor_rest = actor
    critic_w, critic_pre, critic_rest = critic
    torch.cat(
        (
            torch.cat((actor_w.flatten(1), actor_pre.sum(1), *actor_rest), 1).flatten(),
            torch.cat(
                (
                    one_per_row(critic_w).flatten(1),
                    one_per_row(critic_pre.sum(1, keepdim=True)).flatten(1),
                    *critic_rest,
                ),
                1,
            ).flatten(),
            -entropy_gap,
        ),
        out=agent.grad,
    )
    return {
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "alpha_loss": -agent.log_alpha * entropy_gap,
        "alpha": agent.log_alpha.exp().clone(),
        "entropy": -log_prob.mean(-1),
    }
