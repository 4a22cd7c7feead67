"""Replay: the ring buffer R^RB of transitions, and the n-step rows an episode is stored as
(:func:`n_step_rows`, one episode at its end; :class:`NStepRows`, N vehicles step by step).

A row holds (s, a, R, s', done, γ^m): with n-step returns R = Σ_{k<m} γ^k r_{t+k} and the
bootstrap discount γ^m, m = n or fewer at the episode's end; done = 1 only where the episode
*terminated* there (a time-limit truncation keeps its bootstrap). Beside R it holds P = Σ_{k<m}
γ^k p_{t+k}, the discounted count of the passes that missed in those steps (p, from the
vehicles: agent.mdp.rewards.passed_of), so a penalty per pass whose weight w changes during
training is R − w·P for every row at once (agent/learner/ddpg.py's pass curriculum: the rewards
already in the buffer are recomputed, not only the new ones).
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


VECTORS = ("obs", "act", "next_obs", "demo_act")     # the columns with a width; rew, done, discount, passes are numbers


class ReplayBuffer:
    """R^RB: a ring of preallocated rows; the oldest transitions go first when full.

    Each row holds (s, a, R, s', done, γ^m): R and γ^m are the n-step return and the discount of
    its bootstrap (γ for a one-step row). Each row also holds ``is_demo`` (flown by a
    demonstrator) and ``demo_act`` (the demonstrator's own action, the behaviour-cloning target;
    = ``act`` unless given). Demo rows age out of the ring like any other.

    The float columns live side by side in one float32 matrix ``data`` (``obs``, ``act``, …
    are column views of it), so a mini-batch is one gather (:meth:`batch`), not one per column.
    """
    COLUMNS = ("obs", "act", "rew", "next_obs", "done", "discount", "is_demo", "demo_act", "passes")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, gamma: float = 0.99):
        self.capacity = capacity
        self.gamma = gamma                  # the discount of a one-step row (add without ``discount``)
        widths = {"obs": obs_dim, "act": act_dim, "rew": 1, "next_obs": obs_dim, "done": 1, "discount": 1,
                  "demo_act": act_dim, "passes": 1}
        ends = np.cumsum(list(widths.values()))
        self.slices = {k: slice(int(e - w), int(e)) for (k, w), e in zip(widths.items(), ends)}
        self.data = np.zeros((capacity, int(ends[-1])), dtype=np.float32)
        for k, col in self.columns(self.data).items():     # the column views
            setattr(self, k, col)
        # rew: the n-step return R; done: 1 = terminated (no bootstrap); discount: γ^m of the bootstrap;
        # passes: P, the discounted passes of the same steps (module docstring)
        self.is_demo = np.zeros(capacity, dtype=bool)           # flown by a demonstrator
        self.ptr = 0       # next row to write
        self.size = 0      # valid rows
        self._demo_rows: np.ndarray | None = None   # sorted demo row indices; None = to recompute

    def add(self, obs, act, rew: float, next_obs, terminated: bool, demo: bool = False, demo_act=None,
            discount: float | None = None) -> None:
        """Store one transition (:meth:`add_rows` stores many at once)."""
        self.add_rows(np.asarray(obs, np.float32)[None], np.asarray(act, np.float32)[None], [rew],
                      np.asarray(next_obs, np.float32)[None], [terminated],
                      None if discount is None else [discount], demo,
                      None if demo_act is None else np.asarray(demo_act, np.float32)[None])

    def add_rows(self, obs, act, rew, next_obs, terminated, discount=None, demo: bool = False, demo_act=None,
                 passes=None) -> None:
        """Store R transitions at once (rows of the arguments; ``discount`` None: one-step rows, γ;
        ``passes`` None: no passes)."""
        n = len(obs)
        if n == 0:
            return
        if n > self.capacity:                 # only the newest ``capacity`` rows can stay
            cut = slice(n - self.capacity, n)
            obs, act, rew, next_obs, terminated = obs[cut], act[cut], np.asarray(rew)[cut], next_obs[cut], \
                np.asarray(terminated)[cut]
            discount = None if discount is None else np.asarray(discount)[cut]
            demo_act = None if demo_act is None else demo_act[cut]
            passes = None if passes is None else np.asarray(passes)[cut]
            n = self.capacity
        idx = (self.ptr + np.arange(n)) % self.capacity
        rows = np.empty((n, self.data.shape[1]), dtype=np.float32)
        sl = self.slices
        rows[:, sl["obs"]], rows[:, sl["act"]], rows[:, sl["next_obs"]] = obs, act, next_obs
        rows[:, sl["rew"].start], rows[:, sl["done"].start] = rew, terminated
        rows[:, sl["discount"].start] = self.gamma if discount is None else discount
        rows[:, sl["demo_act"]] = act if demo_act is None else demo_act
        rows[:, sl["passes"].start] = 0.0 if passes is None else passes
        self.data[idx] = rows
        if demo or self.is_demo[idx].any():
            self._demo_rows = None
        self.is_demo[idx] = demo
        self.ptr = int((self.ptr + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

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

    def batch(self, idx: np.ndarray) -> np.ndarray:
        """Rows ``idx`` of ``data`` (one gather): split them with :meth:`columns`."""
        return self.data.take(idx, axis=0)

    def columns(self, rows) -> dict:
        """The named columns of rows of ``data`` (numpy or torch, any leading axes: views, no copies)."""
        return {k: rows[..., sl] if k in VECTORS else rows[..., sl.start] for k, sl in self.slices.items()}

    def rows(self, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        """(obs, act, rew, next_obs, done, discount, is_demo, demo_act, passes) of rows ``idx``."""
        cols = self.columns(self.batch(idx))
        cols["is_demo"] = self.is_demo[idx]
        return tuple(cols[k] for k in self.COLUMNS)

    def sample(self, batch: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """``batch`` rows drawn uniformly (with replacement): (obs, act, rew, next_obs, done, discount)."""
        return self.rows(self.sample_indices(batch, rng))[:6]

    def __len__(self) -> int:
        return self.size

    def state_dict(self) -> dict:
        """Valid rows only, a torch tensor per column (so checkpoints load with ``weights_only=True``)."""
        n = self.size
        return {"capacity": self.capacity, "ptr": self.ptr, "size": n,
                **{k: torch.from_numpy(np.ascontiguousarray(getattr(self, k)[:n])) for k in self.COLUMNS}}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`; rows from files without a discount column are one-step (γ),
        without a passes column passless (0)."""
        if state["capacity"] != self.capacity or state["obs"].shape[1:] != self.obs.shape[1:] \
                or state["act"].shape[1:] != self.act.shape[1:]:
            raise ValueError(f"replay buffer of capacity {state['capacity']}, obs {tuple(state['obs'].shape[1:])}, "
                             f"act {tuple(state['act'].shape[1:])} does not fit capacity {self.capacity}, "
                             f"obs {self.obs.shape[1:]}, act {self.act.shape[1:]}")
        n = state["size"]
        cols = {"is_demo": torch.zeros(n, dtype=torch.bool), "demo_act": state["act"],
                "discount": torch.full((n,), self.gamma, dtype=torch.float32),
                "passes": torch.zeros(n, dtype=torch.float32), **state}
        for k in self.COLUMNS:
            getattr(self, k)[:n] = cols[k].numpy()
        self.ptr, self.size, self._demo_rows = state["ptr"], n, None


class NStepRows:
    """The n-step rows of N vehicles' episodes, made step by step as the vehicles fly together.

    :meth:`push` takes one step of every vehicle and returns the rows it completes: a vehicle's
    row for step t − n + 1 once it has flown n steps (R = Σ_{k<n} γ^k r, bootstrap from this
    step's next observation, γ^n, done 0), and at an episode's end every row still open (m < n
    steps to the end, done = terminated). Over an episode these are exactly :func:`n_step_rows`'
    rows (tests/test_ddpg.py checks it), in the order they complete. The passes of each step
    (``push(passes=…)``) are summed into each row's P the way the rewards are into R.
    """

    def __init__(self, n_envs: int, obs_dim: int, act_dim: int, n: int, gamma: float):
        self.n, self.gamma = n, gamma
        self.obs = np.zeros((n, n_envs, obs_dim), np.float32)     # the last n steps, newest at index n − 1
        self.act = np.zeros((n, n_envs, act_dim), np.float32)
        self.rew = np.zeros((n, n_envs), np.float64)
        self.passes = np.zeros((n, n_envs), np.float64)
        self.count = np.zeros(n_envs, dtype=np.int64)            # open steps of each vehicle's episode (≤ n)
        self.powers = gamma ** np.arange(n + 1)

    def push(self, obs, act, rew, next_obs, terminated, truncated, valid=None, passes=None) -> dict:
        """One step of every vehicle (arrays with a leading axis N); ``valid`` False: no step for
        that vehicle now (e.g. the reset step of an autoreset); ``passes``: each step's passes that
        missed (None: none). The completed rows as a dict of arrays obs, act, rew, next_obs, done,
        discount, passes and vehicle (whose row it is)."""
        terminated = np.asarray(terminated, bool)
        ended = terminated | np.asarray(truncated, bool)
        live = np.ones(len(self.count), bool) if valid is None else np.asarray(valid, bool)
        passes = np.zeros(len(self.count)) if passes is None else passes
        for hist, new in ((self.obs, obs), (self.act, act), (self.rew, rew), (self.passes, passes)):
            hist[:-1, live] = hist[1:, live]                  # advanced indexing: the right side is a copy
            hist[-1, live] = np.asarray(new)[live]
        self.count[live] = np.minimum(self.count[live] + 1, self.n)
        next_obs = np.asarray(next_obs)
        out = {k: [] for k in _ROW_KEYS}
        full = np.flatnonzero(live & ~ended & (self.count == self.n))
        if len(full):                              # the common case, all at once
            out["obs"].append(self.obs[0, full]), out["act"].append(self.act[0, full])
            out["rew"].append(self.powers[:self.n] @ self.rew[:, full])
            out["passes"].append(self.powers[:self.n] @ self.passes[:, full])
            out["next_obs"].append(next_obs[full]), out["done"].append(np.zeros(len(full)))
            out["discount"].append(np.full(len(full), self.powers[self.n])), out["vehicle"].append(full)
        for i in np.flatnonzero(live & ended):     # an episode's end: every open row, done if terminated
            self._close(out, i, next_obs[i], bool(terminated[i]))
        return _stack_rows(out, self.obs.shape[2], self.act.shape[2])

    def _close(self, out: dict, i: int, next_obs, done: bool, between: bool = False) -> None:
        """Vehicle i's open rows into ``out``, bootstrapping from ``next_obs`` unless ``done``.
        ``between``: called between pushes (a cut), when a full window's oldest row already went
        out with the last push."""
        first = self.n - self.count[i] + (1 if between and self.count[i] == self.n else 0)
        for j in range(first, self.n):
            m = self.n - j
            out["obs"].append(self.obs[j, i]), out["act"].append(self.act[j, i])
            out["rew"].append(self.powers[:m] @ self.rew[j:, i])
            out["passes"].append(self.powers[:m] @ self.passes[j:, i])
            out["next_obs"].append(next_obs), out["done"].append(float(done))
            out["discount"].append(self.powers[m]), out["vehicle"].append(i)
        self.count[i] = 0

    def cut(self, next_obs) -> dict:
        """Every vehicle's open rows now, as at a time limit (bootstrapped from its ``next_obs``):
        the episodes in flight end here (before an evaluation takes the vehicles)."""
        out = {k: [] for k in _ROW_KEYS}
        for i in np.flatnonzero(self.count > 0):
            self._close(out, i, np.asarray(next_obs)[i], False, between=True)
        return _stack_rows(out, self.obs.shape[2], self.act.shape[2])

    def drop(self, vehicles) -> None:
        """Forget the open rows of ``vehicles`` (bool mask or indices): their episode was lost."""
        self.count[vehicles] = 0


_ROW_KEYS = ("obs", "act", "rew", "next_obs", "done", "discount", "passes", "vehicle")


def _stack_rows(out: dict, obs_dim: int, act_dim: int) -> dict:
    """Lists of single rows and row blocks as one array per column."""
    def cat(k, width):
        parts = [np.asarray(p).reshape(-1, width) if width else np.asarray(p, dtype=np.float64).reshape(-1)
                 for p in out[k]]
        if not parts:
            return np.zeros((0, width) if width else 0, np.float32 if width else np.float64)
        return np.concatenate(parts)
    widths = {"obs": obs_dim, "act": act_dim, "next_obs": obs_dim}      # the rest are numbers
    rows = {k: cat(k, widths.get(k, 0)) for k in _ROW_KEYS}
    rows["vehicle"] = rows["vehicle"].astype(np.int64)
    return rows
