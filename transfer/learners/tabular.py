"""Exact ML-IRL on tabular MDPs (paper Alg. 1), to check the paper's claims numerically.

Everything is computed exactly: soft policy evaluation by linear solves, discounted occupancy
measures, the likelihood L(theta) and its gradient (Lemma 1). Rewards are linear in features,
r(s, a; theta) = phi(s, a)^T theta; one-hot state features give a state-only reward r(s),
one-hot state-action features a state-action reward r(s, a).

Entropy is the discounted causal entropy H(pi) = E_pi[sum_t gamma^t -log pi(a_t|s_t)], so the
soft-optimal policy is pi(a|s) = exp(Q(s, a) - V(s)), V(s) = log sum_a exp Q(s, a).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def logsumexp(x: np.ndarray, axis: int, keepdims: bool = False) -> np.ndarray:
    top = x.max(axis=axis, keepdims=True)
    out = top + np.log(np.exp(x - top).sum(axis=axis, keepdims=True))
    return out if keepdims else out.squeeze(axis)


@dataclass(frozen=True)
class TabularMDP:
    """Transitions P[s, a, s'], initial distribution rho[s], discount gamma."""

    P: np.ndarray
    rho: np.ndarray
    gamma: float

    @property
    def n_states(self) -> int:
        return self.P.shape[0]

    @property
    def n_actions(self) -> int:
        return self.P.shape[1]


# ---------------------------------------------------------------------------------- building blocks
def soft_policy_evaluation(mdp: TabularMDP, reward: np.ndarray, policy: np.ndarray) -> np.ndarray:
    """Q^soft_{r, pi} (eq. 4): solve V = sum_a pi (r + H + gamma P V) exactly; returns Q (S, A)."""
    entropy = -(policy * np.log(np.clip(policy, 1e-300, None))).sum(1)
    r_pi = (policy * reward).sum(1) + entropy
    P_pi = np.einsum("sa,sat->st", policy, mdp.P)
    V = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi, r_pi)
    return reward + mdp.gamma * mdp.P @ V


def soft_improvement(Q: np.ndarray) -> np.ndarray:
    """pi(a|s) proportional to exp Q(s, a) (eq. 5)."""
    return np.exp(Q - logsumexp(Q, axis=1, keepdims=True))


def soft_optimal(
    mdp: TabularMDP, reward: np.ndarray, tol: float = 1e-12, max_iter: int = 100_000
) -> tuple[np.ndarray, np.ndarray]:
    """The optimal soft policy pi_theta of (3a) and its Q, by soft value iteration."""
    V = np.zeros(mdp.n_states)
    for _ in range(max_iter):
        Q = reward + mdp.gamma * mdp.P @ V
        V_new = logsumexp(Q, axis=1)
        if np.max(np.abs(V_new - V)) < tol:
            V = V_new
            break
        V = V_new
    Q = reward + mdp.gamma * mdp.P @ V
    return soft_improvement(Q), Q


def occupancy(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """Discounted state-action occupancy d(s, a) = sum_t gamma^t Pr(s_t = s, a_t = a)."""
    P_pi = np.einsum("sa,sat->st", policy, mdp.P)
    mu = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi.T, mdp.rho)
    return mu[:, None] * policy


def log_likelihood(mdp: TabularMDP, expert_occupancy: np.ndarray, policy: np.ndarray) -> float:
    """L = E_{tau ~ pi_E}[sum_t gamma^t log pi(a_t|s_t)] (ML-IRL objective)."""
    return float((expert_occupancy * np.log(np.clip(policy, 1e-300, None))).sum())


def causal_entropy(mdp: TabularMDP, policy: np.ndarray) -> float:
    """H(pi) = E_pi[sum_t gamma^t -log pi(a_t|s_t)]."""
    return float(-(occupancy(mdp, policy) * np.log(np.clip(policy, 1e-300, None))).sum())


def true_return(mdp: TabularMDP, policy: np.ndarray, reward: np.ndarray) -> float:
    """Expected discounted return (without entropy)."""
    return float((occupancy(mdp, policy) * reward).sum())


# ---------------------------------------------------------------------------------- ML-IRL
@dataclass(frozen=True)
class LinearReward:
    """r(s, a; theta) = phi(s, a)^T theta with features phi of shape (S, A, d)."""

    features: np.ndarray

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        return self.features @ theta

    @classmethod
    def state_only(cls, mdp: TabularMDP) -> LinearReward:
        return cls(np.repeat(np.eye(mdp.n_states)[:, None, :], mdp.n_actions, axis=1))

    @classmethod
    def state_action(cls, mdp: TabularMDP) -> LinearReward:
        return cls(np.eye(mdp.n_states * mdp.n_actions).reshape(mdp.n_states, mdp.n_actions, -1))


def likelihood(
    mdp: TabularMDP, reward: LinearReward, expert_occupancy: np.ndarray, theta: np.ndarray
) -> float:
    """L(theta) with pi_theta the exact soft-optimal policy of r(.; theta)."""
    policy, _ = soft_optimal(mdp, reward(theta))
    return log_likelihood(mdp, expert_occupancy, policy)


def gradient(
    mdp: TabularMDP, reward: LinearReward, expert_occupancy: np.ndarray, policy: np.ndarray
) -> np.ndarray:
    """Lemma 1 with pi in place of pi_theta: E_{pi_E}[sum gamma^t grad r] - E_pi[sum gamma^t grad r]."""
    return np.einsum("sa,sad->d", expert_occupancy - occupancy(mdp, policy), reward.features)


@dataclass
class MLIRLRun:
    theta: np.ndarray
    policy: np.ndarray
    grad_norms_sq: np.ndarray  # ||grad L(theta_k)||^2 at every iterate (exact, with pi_theta_k)


def ml_irl(
    mdp: TabularMDP,
    reward: LinearReward,
    expert_occupancy: np.ndarray,
    iterations: int,
    step_size: float,
    track_gradient: bool = False,
) -> MLIRLRun:
    """Alg. 1 with exact expectations: one soft policy iteration step, one reward ascent step.

    Policy evaluation and improvement: pi_{k+1} ∝ exp Q^soft_{r_theta_k, pi_k}; gradient
    estimate g_k = E_{pi_E}[h] - E_{pi_{k+1}}[h]; update theta_{k+1} = theta_k + alpha g_k.
    """
    theta = np.zeros(reward.features.shape[-1])
    policy = np.full((mdp.n_states, mdp.n_actions), 1.0 / mdp.n_actions)
    norms = []
    for _ in range(iterations):
        if track_gradient:
            exact_policy, _ = soft_optimal(mdp, reward(theta), tol=1e-10)
            norms.append(float(np.sum(gradient(mdp, reward, expert_occupancy, exact_policy) ** 2)))
        policy = soft_improvement(soft_policy_evaluation(mdp, reward(theta), policy))
        theta = theta + step_size * gradient(mdp, reward, expert_occupancy, policy)
    return MLIRLRun(theta, policy, np.array(norms))


# ---------------------------------------------------------------------------------- gridworlds
MOVES = np.array([(-1, 0), (0, 1), (1, 0), (0, -1)])  # up, right, down, left


def gridworld(
    size: int,
    gamma: float = 0.9,
    slip: float = 0.1,
    action_order: tuple[int, ...] = (0, 1, 2, 3),
    start: int = 0,
) -> TabularMDP:
    """A size x size grid; action i moves along ``MOVES[action_order[i]]`` with prob 1 - slip and
    to a uniformly random neighbour otherwise; moves off the grid stay in place."""
    n = size * size
    P = np.zeros((n, 4, n))
    for s in range(n):
        row, col = divmod(s, size)
        targets = []
        for dr, dc in MOVES:
            r, c = min(max(row + dr, 0), size - 1), min(max(col + dc, 0), size - 1)
            targets.append(r * size + c)
        for a in range(4):
            P[s, a, targets[action_order[a]]] += 1 - slip
            for t in targets:
                P[s, a, t] += slip / 4
    rho = np.zeros(n)
    rho[start] = 1.0
    return TabularMDP(P, rho, gamma)
