"""The learner's networks: the actor μ(s|θ^μ) and the critic Q(s, a|θ^Q) (thesis §2.5.2.2).

Lillicrap's initialisation: hidden layers U(±1/√f), f the fan-in; the final layers U(±3e-3), so
initial actions and Q-values are near zero. Layer shapes are the config's (DDPGConfig
``actor_hidden``, ``critic_hidden``, ``critic_action_layer``).
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn


def _fan_in_init(layer: nn.Linear, gen: torch.Generator, bound: float | None = None) -> nn.Linear:
    """U(±1/√f) with f the layer's fan-in (Lillicrap; thesis §2.5.2.2), or U(±bound)."""
    b = 1.0 / np.sqrt(layer.in_features) if bound is None else bound
    with torch.no_grad():
        layer.weight.uniform_(-b, b, generator=gen)
        layer.bias.uniform_(-b, b, generator=gen)
    return layer


FINAL_INIT = 3e-3   # final layers U(±3e-3): initial actions and Q-values near zero (§2.5.2.2)
ROW_BLOCK = 16      # rows of every forward of Actor.act_rows (zero-padded)


class Actor(nn.Module):
    """μ(s|θ^μ): obs → hidden ReLU layers → tanh → action in [−1, 1]."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], gen: torch.Generator):
        super().__init__()
        sizes = (obs_dim, *hidden)
        self.hidden = nn.ModuleList(_fan_in_init(nn.Linear(a, b), gen) for a, b in zip(sizes[:-1], sizes[1:]))
        self.out = _fan_in_init(nn.Linear(sizes[-1], act_dim), gen, FINAL_INIT)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs
        for layer in self.hidden:
            x = torch.relu(layer(x))
        return torch.tanh(self.out(x))

    def act_rows(self, obs: np.ndarray) -> np.ndarray:
        """μ(s) of each row of ``obs`` (n × obs_dim), float64, in forwards of ROW_BLOCK rows,
        zero-padded. Every forward has the same shape, so a row's action has the same bits
        whatever the other rows are and wherever it sits among them; a plain batched matmul
        differs from the one-row forward in the last bit, and a closed loop carries that on.
        One pilot flying 1 or N vehicles therefore flies each episode the same (agent/fleet.py;
        tests/test_fleet.py checks the invariance)."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.hidden[0].in_features)
        n = len(obs)
        out = np.empty((n, self.out.out_features))
        block = torch.zeros(ROW_BLOCK, obs.shape[1])
        with torch.inference_mode():
            for k in range(0, n, ROW_BLOCK):
                part = obs[k:k + ROW_BLOCK]
                block.zero_()
                block[:len(part)] = torch.from_numpy(part)
                out[k:k + len(part)] = self(block)[:len(part)].numpy()
        return out


class Critic(nn.Module):
    """Q(s, a|θ^Q) with ReLU layers. ``action_layer="second"`` (Lillicrap, §2.5.2.2): obs → layer 1;
    [layer 1, action] → layer 2 (…) → Q. ``"input"`` (Fujimoto): [obs, action] → layers → Q."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], gen: torch.Generator,
                 action_layer: str = "second"):
        super().__init__()
        self.action_at_input = action_layer == "input"
        if self.action_at_input:
            ins = (obs_dim + act_dim, *hidden[:-1])
        else:
            ins = (obs_dim, hidden[0] + act_dim, *hidden[1:-1])   # the action joins the input of layer 2
        self.hidden = nn.ModuleList(_fan_in_init(nn.Linear(a, b), gen) for a, b in zip(ins, hidden))
        self.out = _fan_in_init(nn.Linear(hidden[-1], 1), gen, FINAL_INIT)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        if self.action_at_input:
            x = torch.cat([obs, act], dim=-1)
            for layer in self.hidden:
                x = torch.relu(layer(x))
        else:
            x = torch.relu(self.hidden[0](obs))
            x = torch.cat([x, act], dim=-1)
            for layer in self.hidden[1:]:
                x = torch.relu(layer(x))
        return self.out(x).squeeze(-1)
