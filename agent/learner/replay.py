"""Replay: the ring buffer R^RB of transitions, and the n-step rows an episode is stored as.

A row holds (s, a, R, s', done, γ^m): with n-step returns R = Σ_{k<m} γ^k r_{t+k} and the
bootstrap discount γ^m, m = n or fewer at the episode's end; done = 1 only where the episode
*terminated* there (a time-limit truncation keeps its bootstrap).
"""
from __future__ import annotations

import numpy as np
import torch


def n_step_rows(rewards, terminated: bool, gamma: float, n: int):
    """n-step targets of one episode's rewards r_0 … r_{T−1} (the last step terminated or not).

    Returns, per step t, ``(R_t, j_t, g_t, done_t)``: R_t = Σ_{k=0}^{m−1} γ^k r_{t+k} with
    m = min(n, T − t); the bootstrap observation is the next-observation of step j_t = t + m − 1;
    g_t = γ^m; done_t = terminated and j_t is the last step (only then is there no bootstrap).
    """
    T = len(rewards)
    out = []
    for t in range(T):
        m = min(n, T - t)
        R = sum(gamma ** k * float(rewards[t + k]) for k in range(m))
        j = t + m - 1
        out.append((R, j, gamma ** m, bool(terminated and j == T - 1)))
    return out


class ReplayBuffer:
    """R^RB: a ring of preallocated numpy arrays; the oldest transitions go first when full.

    Each row holds (s, a, R, s', done, γ^m): R and γ^m are the n-step return and the discount of
    its bootstrap (γ for a one-step row). Each row also holds ``is_demo`` (flown by a
    demonstrator) and ``demo_act`` (the demonstrator's own action, the behaviour-cloning target;
    = ``act`` unless given). Demo rows age out of the ring like any other.
    """
    COLUMNS = ("obs", "act", "rew", "next_obs", "done", "discount", "is_demo", "demo_act")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, gamma: float = 0.99):
        self.capacity = capacity
        self.gamma = gamma                  # the discount of a one-step row (add without ``discount``)
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.act = np.zeros((capacity, act_dim), dtype=np.float32)
        self.rew = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.done = np.zeros(capacity, dtype=np.float32)        # 1 = terminated (no bootstrap)
        self.discount = np.zeros(capacity, dtype=np.float32)    # γ^m of the bootstrap
        self.is_demo = np.zeros(capacity, dtype=bool)           # flown by a demonstrator
        self.demo_act = np.zeros((capacity, act_dim), dtype=np.float32)   # the demonstrator's action
        self.ptr = 0       # next row to write
        self.size = 0      # valid rows
        self._demo_rows: np.ndarray | None = None   # sorted demo row indices; None = to recompute

    def add(self, obs, act, rew: float, next_obs, terminated: bool, demo: bool = False, demo_act=None,
            discount: float | None = None) -> None:
        i = self.ptr
        self.obs[i], self.act[i], self.rew[i] = obs, act, rew
        self.next_obs[i], self.done[i] = next_obs, float(terminated)
        self.discount[i] = self.gamma if discount is None else discount
        if demo or self.is_demo[i]:
            self._demo_rows = None
        self.is_demo[i], self.demo_act[i] = demo, act if demo_act is None else demo_act
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    @property
    def demo_rows(self) -> np.ndarray:
        """Indices of the valid demo rows, ascending."""
        if self._demo_rows is None:
            self._demo_rows = np.flatnonzero(self.is_demo[:self.size])
        return self._demo_rows

    def sample_indices(self, batch: int, rng: np.random.Generator, demo_fraction: float = 0.0) -> np.ndarray:
        """``batch`` row indices drawn with replacement: uniformly over the valid rows, or, with
        ``demo_fraction`` > 0 and demo rows present, round(demo_fraction · batch) uniformly over the
        demo rows first and the rest uniformly over the other rows (all demo if there are no others)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        d = self.demo_rows if demo_fraction > 0 else ()
        if len(d) == 0:
            return rng.integers(0, self.size, size=batch)
        n_other = self.size - len(d)
        n_demo = batch if n_other == 0 else int(round(demo_fraction * batch))
        demo = d[rng.integers(0, len(d), size=n_demo)]
        # j-th non-demo row = j + (number of demo rows before it); d[k] − k non-demo rows precede
        # demo row k, so that number is how many of the (ascending) d[k] − k are <= j.
        j = rng.integers(0, n_other, size=batch - n_demo)
        other = j + np.searchsorted(d - np.arange(len(d)), j, side="right")
        return np.concatenate([demo, other])

    def rows(self, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        """(obs, act, rew, next_obs, done, discount, is_demo, demo_act) of rows ``idx``."""
        return tuple(getattr(self, k)[idx] for k in self.COLUMNS)

    def sample(self, batch: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """``batch`` rows drawn uniformly (with replacement): (obs, act, rew, next_obs, done, discount)."""
        return self.rows(self.sample_indices(batch, rng))[:6]

    def __len__(self) -> int:
        return self.size

    def state_dict(self) -> dict:
        """Valid rows only, as torch tensors (so checkpoints load with ``weights_only=True``)."""
        n = self.size
        return {"capacity": self.capacity, "ptr": self.ptr, "size": n,
                **{k: torch.from_numpy(getattr(self, k)[:n].copy()) for k in self.COLUMNS}}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`; rows from files without a discount column are one-step (γ)."""
        if state["capacity"] != self.capacity or state["obs"].shape[1:] != self.obs.shape[1:] \
                or state["act"].shape[1:] != self.act.shape[1:]:
            raise ValueError(f"replay buffer of capacity {state['capacity']}, obs {tuple(state['obs'].shape[1:])}, "
                             f"act {tuple(state['act'].shape[1:])} does not fit capacity {self.capacity}, "
                             f"obs {self.obs.shape[1:]}, act {self.act.shape[1:]}")
        n = state["size"]
        cols = {"is_demo": torch.zeros(n, dtype=torch.bool), "demo_act": state["act"],
                "discount": torch.full((n,), self.gamma, dtype=torch.float32), **state}
        for k in self.COLUMNS:
            getattr(self, k)[:n] = cols[k].numpy()
        self.ptr, self.size, self._demo_rows = state["ptr"], n, None
