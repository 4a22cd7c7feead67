"""The update formulas of DDPG and TD3, each a small pure function of tensors (thesis §2.5;
Fujimoto et al. 2018): the TD target (eq 2.31), TD3's clipped double-Q (and WD3's softening),
target-policy smoothing, and the soft target update (eq 2.34)."""
from __future__ import annotations

import torch
from torch import nn


def td_target(r, done, q_next, gamma):
    """y = r + γ (1 − done) Q'(s', μ'(s')) (eq 2.31, Algorithm 1); done = *terminated* only.

    ``gamma`` may be a number or, for n-step rows, each row's own γ^m. A terminated transition
    has no future, y = r. Truncated (time-limit) transitions must be passed with done = 0: the
    state is not terminal and its value is still bootstrapped. Works on torch tensors and numpy
    arrays alike.
    """
    return r + gamma * (1.0 - done) * q_next


def twin_min(q1, q2, weight: float = 1.0):
    """TD3's clipped double-Q: the smaller of the two target critics' values, per row; with
    ``weight`` β < 1, β·min + (1 − β)·mean (WD3, He & Hou 2020; β = 1 is TD3, 0 the plain mean)."""
    low = torch.minimum(q1, q2)
    return low if weight == 1.0 else weight * low + (1.0 - weight) * 0.5 * (q1 + q2)


def smoothed_target_action(a_next: torch.Tensor, sigma: float, clip: float, z: torch.Tensor | None):
    """TD3 target-policy smoothing: μ'(s') + clip(ε, −c, c), ε = σ z with z ~ N(0, 1) drawn by the
    caller (each seed from its own generator), then clipped to [−1, 1]. σ = 0: μ'(s') itself."""
    if sigma == 0:
        return a_next
    return (a_next + (z * sigma).clamp(-clip, clip)).clamp(-1.0, 1.0)


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """θ' ← τ θ + (1 − τ) θ' for every parameter (eq 2.34), written θ' + τ (θ − θ') (a lerp: one
    op for all parameters at once)."""
    torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)
