"""The noise-free pilot of a trained actor, in numpy: what every evaluation flies (no torch).

A trained actor μ(s) is a small MLP (obs → ReLU layers → tanh, agent/learner/networks.py's ``Actor``). Flying
it needs three matrix products a decision, so evaluation does them here, in float32 like the
network was trained: ``agent-fly`` then never imports torch (its import was ~3 s of a 5 s
24-episode command on the shared 2-core VM, and a torch forward of one 64-64 actor ~0.4 ms
where this one costs ~0.03 ms). The same class flies the trainer's held-out evaluations and
Ray workers' evaluations, so one policy gives the same flights wherever it is evaluated.

Batch invariance: :meth:`MLPPolicy.act_rows` multiplies a stack of one-row matrices (n × 1 ×
obs_dim), so numpy runs the same one-row product for every row, and a row's action has the same
bits whatever the other rows are and wherever it sits among them. A product of the n rows as one
matrix does not promise that: on a 2-core AMD EPYC VM OpenBLAS gave rows 6-10 of a zero-padded
16-row block (the scheme this replaced) other last bits than the same rows at the top of the
block, and a closed loop carries a last bit on. One pilot flying 1 or N vehicles therefore flies
each episode the same (agent/vehicles/fleet.py; tests/test_policy.py and tests/test_fleet.py check it).

:func:`load` reads a checkpoint written by ``agent-train`` (agent/learner/checkpoint.py
:func:`~agent.learner.checkpoint.read_arrays`, torch-free) into the policy and the facts ``agent-fly``
reports about it.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from agent.learner.checkpoint import CheckpointError, read_arrays

POLICY_KIND = "quadsitl-policy/1"      # the ``extra`` kind of a checkpoint agent-fly can fly (agent-train writes it)


class MLPPolicy:
    """μ(s) = tanh(W_out · relu(… relu(W_1 s + b_1) …) + b_out), float32, batch-invariant (module docstring)."""

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]]):
        if not layers:
            raise ValueError("an actor has at least its output layer")
        self.layers = [(np.ascontiguousarray(np.asarray(W, dtype=np.float32).T),
                        np.asarray(b, dtype=np.float32)) for W, b in layers]   # W stored as (in, out)
        for (Wa, _), (Wb, _) in zip(self.layers[:-1], self.layers[1:]):
            if Wa.shape[1] != Wb.shape[0]:
                raise ValueError(f"layer sizes do not chain: {Wa.shape[1]} outputs into {Wb.shape[0]} inputs")
        self.obs_dim = self.layers[0][0].shape[0]
        self.act_dim = self.layers[-1][0].shape[1]

    @classmethod
    def from_state_dict(cls, state: dict) -> "MLPPolicy":
        """From an ``Actor``'s parameters (``hidden.0.weight``, ``hidden.0.bias``, …, ``out.weight``,
        ``out.bias``) as arrays or tensors (nn.Linear's weight is (out, in))."""
        def arr(v):
            return v.detach().cpu().numpy() if hasattr(v, "detach") else np.asarray(v)
        try:
            n = len({k.split(".")[1] for k in state if k.startswith("hidden.")})
            names = [f"hidden.{i}" for i in range(n)] + ["out"]
            return cls([(arr(state[f"{m}.weight"]), arr(state[f"{m}.bias"])) for m in names])
        except (KeyError, IndexError) as e:
            raise ValueError(f"not an actor's parameters (missing {e})") from None

    @classmethod
    def of(cls, actor, member: int = 0) -> "MLPPolicy":
        """A snapshot of ``actor``: an ``agent.learner.networks.Actor`` (the current weights of one
        of its members: seed ``member`` of a stack) or an MLPPolicy."""
        return actor if isinstance(actor, cls) else cls.from_state_dict(actor.member_state_dict(member))

    def act_rows(self, obs: np.ndarray) -> np.ndarray:
        """μ(s) of each row of ``obs`` (n × obs_dim) as float64 (n × act_dim), each row a one-row
        product of its own (module docstring: batch invariance)."""
        x = np.asarray(obs, dtype=np.float32).reshape(-1, 1, self.obs_dim)
        last = len(self.layers) - 1
        for i, (W, b) in enumerate(self.layers):
            x = x @ W + b
            x = np.tanh(x) if i == last else np.maximum(x, 0.0)
        return x[:, 0, :].astype(np.float64)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """μ(s) of one observation (the same bits as its row in :meth:`act_rows`)."""
        return self.act_rows(obs)[0]


@dataclass
class LoadedPolicy:
    """A checkpoint as flying needs it: the policy, the learner's facts, the trainer's ``extra``."""
    policy: MLPPolicy
    algorithm: str                 # "ddpg" | "td3"
    env_steps: int                 # transitions the learner had seen when it was saved
    fly_target_actor: bool         # the policy is the target actor (Polyak average), not the actor
    extra: dict                    # what agent-train added: task, observation statistics, policy facts

    @property
    def obs_dim(self) -> int:
        return self.policy.obs_dim


def load(path: str | os.PathLike) -> LoadedPolicy:
    """The flying policy of an ``agent-train`` checkpoint, without torch; CheckpointError naming
    the file if it is missing, damaged or not a learner's checkpoint."""
    state = read_arrays(path)
    try:
        cfg = state["config"]
        target = bool(cfg.get("fly_target_actor", False))
        policy = MLPPolicy.from_state_dict(state["actor_target" if target else "actor"])
        obs_dim, act_dim = int(state["obs_dim"]), int(state["act_dim"])
        loaded = LoadedPolicy(policy, str(cfg.get("algorithm", "ddpg")), int(state["env_steps"]), target,
                              state.get("extra") or {})
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise CheckpointError(f"{path}: incompatible or damaged checkpoint: {e}") from None
    if (policy.obs_dim, policy.act_dim) != (obs_dim, act_dim):
        raise CheckpointError(f"{path}: incompatible checkpoint: its actor maps {policy.obs_dim} → "
                              f"{policy.act_dim}, the file says obs_dim {obs_dim}, act_dim {act_dim}")
    return loaded
