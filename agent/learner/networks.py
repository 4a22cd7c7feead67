"""The learner's networks: the actor μ(s|θ^μ) and the critics Q(s, a|θ^Q) (thesis §2.5.2.2).

Every network here is a *stack* of independent members of one shape: the K actors of K seeds
trained side by side (one for one learner), the C critics of each (TD3's twin: C = 2, DDPG's
one: C = 1). A layer keeps its members' weights stacked, ``weight`` [M, out, in] and ``bias``
[M, out] (member m's are nn.Linear's own, (out, in) and (out)), so

* a 3-D input [M, B, in] runs every member in one batched product (torch.baddbmm): the updates
  and the exploring forward of many vehicles cost one op a layer, not M;
* a 1-D or 2-D input (one learner's observations) runs member 0 with ``F.linear``, the very
  kernel an ``nn.Linear`` uses, so a checkpoint acts with the bits it acted with before the
  stacking (tests/test_ddpg.py checks the shipped policy against those bits).

Member m's outputs depend on member m's weights and inputs only (a batched product multiplies
each member's matrices on their own), which is what keeps side-by-side seeds independent.

Lillicrap's initialisation: hidden layers U(±1/√f), f the fan-in; the final layers U(±3e-3), so
initial actions and Q-values are near zero. Each member draws from its own seed's generator in
the order one learner always did (its actor's layers, then critic 1's, then critic 2's), so a
seed starts from the same weights alone or beside others.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

FINAL_INIT = 3e-3   # final layers U(±3e-3): initial actions and Q-values near zero (§2.5.2.2)


class StackedLinear(nn.Module):
    """M independent linear layers y_m = x_m W_mᵀ + b_m: ``weight`` [M, out, in], ``bias`` [M, out]."""

    def __init__(self, members: int, in_features: int, out_features: int):
        super().__init__()
        self.in_features, self.out_features = in_features, out_features
        self.weight = nn.Parameter(torch.empty(members, out_features, in_features))
        self.bias = nn.Parameter(torch.empty(members, out_features))

    def init_member(self, m: int, gen: torch.Generator, bound: float | None = None) -> None:
        """Member m ~ U(±1/√f) with f the fan-in (Lillicrap; thesis §2.5.2.2), or U(±bound);
        drawn as nn.Linear's (out, in) weight, then its bias."""
        b = 1.0 / math.sqrt(self.in_features) if bound is None else bound
        with torch.no_grad():
            self.weight[m].copy_(torch.empty(self.out_features, self.in_features).uniform_(-b, b, generator=gen))
            self.bias[m].copy_(torch.empty(self.out_features).uniform_(-b, b, generator=gen))

    def forward(self, x: torch.Tensor, detach: bool = False, every: int = 1) -> torch.Tensor:
        """x [M, B, in] → [M, B, out]; ``detach``: the weights as constants (no gradient to them);
        ``every`` c: members 0, c, 2c, … only (x then has M / c members)."""
        w, b = (self.weight.detach(), self.bias.detach()) if detach else (self.weight, self.bias)
        if every > 1:
            w, b = w[::every], b[::every]
        return torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2))

    def one(self, x: torch.Tensor, m: int = 0) -> torch.Tensor:
        """Member m alone on x [..., in] (F.linear: nn.Linear's kernel and bits)."""
        return F.linear(x, self.weight[m], self.bias[m])


class _Stack(nn.Module):
    """Shared by the actor and the critics: layers ``hidden`` + ``out``, members' own state dicts."""
    hidden: nn.ModuleList
    out: StackedLinear

    @property
    def members(self) -> int:
        return self.out.weight.shape[0]

    def layers(self) -> list[StackedLinear]:
        return [*self.hidden, self.out]

    def member_state_dict(self, m: int) -> dict[str, torch.Tensor]:
        """Member m's parameters as one nn.Linear network's (``hidden.0.weight`` (out, in), …,
        ``out.bias``): the layout of checkpoint files and of agent/pilots/policy.py's MLPPolicy."""
        return {k: v[m].detach().clone() for k, v in self.state_dict().items()}

    def load_member_state_dict(self, m: int, state: dict) -> None:
        """Set member m from :meth:`member_state_dict`'s layout (RuntimeError if names or shapes differ)."""
        own = self.state_dict()
        if set(state) != set(own):
            raise RuntimeError(f"parameters {sorted(state)} do not fit {sorted(own)}")
        with torch.no_grad():
            for k, v in own.items():
                src = torch.as_tensor(state[k])
                if src.shape != v.shape[1:]:
                    raise RuntimeError(f"{k}: shape {tuple(src.shape)} does not fit {tuple(v.shape[1:])}")
                v[m].copy_(src)


class Actor(_Stack):
    """μ(s|θ^μ) of K members: obs → hidden ReLU layers → tanh → action in [−1, 1]."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], gens: list[torch.Generator]):
        super().__init__()
        sizes = (obs_dim, *hidden)
        K = len(gens)
        self.hidden = nn.ModuleList(StackedLinear(K, a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.out = StackedLinear(K, sizes[-1], act_dim)
        for k, gen in enumerate(gens):
            for layer in self.hidden:
                layer.init_member(k, gen)
            self.out.init_member(k, gen, FINAL_INIT)

    def forward(self, obs: torch.Tensor, detach: bool = False) -> torch.Tensor:
        """obs [K, B, obs_dim] → actions [K, B, act_dim], every member at once; or obs [obs_dim]
        / [B, obs_dim] → member 0's actions of the same shape (F.linear: a one-learner forward)."""
        x = obs
        if obs.dim() == 3:
            for layer in self.hidden:
                x = torch.relu(layer(x, detach))
            return torch.tanh(self.out(x, detach))
        for layer in self.hidden:
            x = torch.relu(layer.one(x))
        return torch.tanh(self.out.one(x))


class Critics(_Stack):
    """Q(s, a|θ^Q) of K seeds × C critics (member m = k·C + c), ReLU layers.

    ``action_layer="second"`` (Lillicrap, §2.5.2.2): obs → layer 1; [layer 1, action] → layer 2
    (…) → Q. ``"input"`` (Fujimoto): [obs, action] → layers → Q.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], gens: list[torch.Generator],
                 per_seed: int, action_layer: str = "second"):
        super().__init__()
        self.per_seed = per_seed
        self.action_at_input = action_layer == "input"
        if self.action_at_input:
            ins = (obs_dim + act_dim, *hidden[:-1])
        else:
            ins = (obs_dim, hidden[0] + act_dim, *hidden[1:-1])   # the action joins the input of layer 2
        M = len(gens) * per_seed
        self.hidden = nn.ModuleList(StackedLinear(M, a, b) for a, b in zip(ins, hidden))
        self.out = StackedLinear(M, hidden[-1], 1)
        for k, gen in enumerate(gens):
            for c in range(per_seed):
                for layer in self.hidden:
                    layer.init_member(k * per_seed + c, gen)
                self.out.init_member(k * per_seed + c, gen, FINAL_INIT)

    def forward(self, obs: torch.Tensor, act: torch.Tensor, detach: bool = False, first: bool = False) -> torch.Tensor:
        """Q of every critic: obs [K, B, obs_dim], act [K, B, act_dim] → [K, C, B] in one batched
        product a layer; or obs [B, obs_dim], act [B, act_dim] (one learner) → [C, B], each critic
        with F.linear. ``detach``: the critics' weights as constants (the actor's loss); ``first``:
        critic 1 of each seed only (→ [K, 1, B])."""
        if obs.dim() == 2:
            return torch.stack([self._one(obs, act, c) for c in range(1 if first else self.members)])
        K, B = obs.shape[0], obs.shape[1]
        C, every = (1, self.per_seed) if first else (self.per_seed, 1)

        def each(x):                                   # [K, B, d] → [K·C, B, d]: every critic of seed k sees x_k
            return x if C == 1 else x.unsqueeze(1).expand(K, C, B, x.shape[-1]).reshape(K * C, B, x.shape[-1])
        if self.action_at_input:
            x = each(torch.cat([obs, act], dim=-1))
            for layer in self.hidden:
                x = torch.relu(layer(x, detach, every))
        else:
            x = torch.relu(self.hidden[0](each(obs), detach, every))
            x = torch.cat([x, each(act)], dim=-1)
            for layer in self.hidden[1:]:
                x = torch.relu(layer(x, detach, every))
        return self.out(x, detach, every).view(K, C, B)

    def _one(self, obs, act, m: int):
        if self.action_at_input:
            x = torch.cat([obs, act], dim=-1)
            for layer in self.hidden:
                x = torch.relu(layer.one(x, m))
        else:
            x = torch.relu(self.hidden[0].one(obs, m))
            x = torch.cat([x, act], dim=-1)
            for layer in self.hidden[1:]:
                x = torch.relu(layer.one(x, m))
        return self.out.one(x, m).squeeze(-1)
