"""The pilot's observation: what the link gives, relative to the target, scaled (thesis §3.3.4).

Layout, in this order (the default, ``obs_attitude: rotation`` with the near-field copy and the
previous action, has 24 values; the thesis's ``euler`` layout without them 12)::

    [0:3]   position relative to the target, e = pos − target (NED, m)
    [..+3]  near-field copy tanh(e / obs_near_field_m), optional (obs_near_field_m > 0)
    [..+3]  line of sight, optional (obs_line_of_sight): distance d = |e| (m), closing speed
            −v·e/d (m/s, > 0 toward the target), crossing speed |v − (v·ê)ê| (m/s)
    [..+3]  velocity (NED, m/s)
    attitude, one of
      rotation: the 9 entries of R = body FRD → NED (eq 3.25), row by row
      sincos:   sin φ, cos φ, sin θ, cos θ, sin ψ, cos ψ  (roll, pitch, yaw)
      euler:    φ, θ, ψ (rad), the thesis state
    [..+3]  body rates P, Q, R (rad/s)
    [..+3]  previous action (c_T, c_My, c_Mx), optional

Why the rotation matrix (the default): it is continuous everywhere (Euler angles wrap, and
sin/cos of Euler angles is still singular at θ = ±90°), and its last row is the thrust axis in
NED (−R[2] points along the thrust): the quantity that decides where the vehicle accelerates is
then a linear feature, not a product of trigonometric ones. Why the near-field copy: with the
position scaled by ±10 m, the 0.5 m success sphere is 0.05 input units wide; tanh(e / 1 m) is
~linear inside a metre and saturates outside, so the last metre — where success is decided —
gets a feature of its own. Why the previous action: the moment commands act through two
integrations, so the state alone does not show what the vehicle was last told to do.

Why the line of sight: how good a state is depends above all on the distance and on how fast
the vehicle closes on the target and how fast it would pass beside it; from e and v alone those
are products and quotients a small network must learn from data, and where the data are thin
(fast flight, which the training starts reach mostly in random directions) the critic mixes up
fast toward the target with fast away from it (docs/learning.md).

Why relative position: the target is static, so the policy needs only where it is from the
target; this makes it translation-invariant. Why sin/cos of all three angles: the Euler
angles wrap (φ, ψ at ±π), so a raw angle jumps by 2π across the wrap while the attitude barely
changes; sin and cos are continuous, bounded in [−1, 1] and need no reference bounds. Yaw is not
controlled (M_z = 0) but it is not fixed either, and it decides how roll and pitch turn into
north/east acceleration, so the policy must see it. ``euler`` keeps the thesis's raw 12-state
layout (its angles scaled by ±π).

Scaling (``obs_normalization``):

* ``scale01`` — thesis §3.3.4 feature scaling: each value v with reference bounds [lo, hi] maps
  to (v − lo)/(hi − lo), in [0, 1] while v stays inside the bounds (positions may leave them;
  the thesis accepts that, "as long as the values are mapped into the range [0, 1] most of the time");
* ``scale11`` — the same map stretched to [−1, 1], 2(v − lo)/(hi − lo) − 1 (default): with
  symmetric bounds it is v/hi, zero-centred, which suits ReLU layers better than [0, 1];
* ``running`` — standardization by a running mean and variance (:class:`RunningNorm`, as
  Lillicrap/SB3 ``VecNormalize``; clipped to ±``obs_running_clip``). Observations are normalized
  when built and stored normalized (as the thesis stores scaled states): statistics settle
  within the first thousands of steps; call ``freeze()`` for evaluation, and checkpoint
  ``state_dict()`` with the policy.

Bounds (task.yaml): ±obs_pos_bound_m for relative position, ±obs_vel_bound_mps for velocity,
±obs_rate_bound_rad_s for rates, [−1, 1] for the near-field copy, rotation entries, sin/cos and
actions, ±π for raw Euler angles.
"""
from __future__ import annotations

import math

import numpy as np

from agent.mdp.rowmath import ARRAYS, FLOATS
from agent.mdp.task import TaskConfig


def describe(cfg: TaskConfig) -> dict:
    """What a policy observes and how it acts, in words and numbers (the ``policy.observation``
    block of agent-fly --json and of checkpoints)."""
    return {"dim": ObservationBuilder(cfg).obs_dim, "attitude": cfg.obs_attitude,
            "normalization": cfg.obs_normalization, "near_field_m": cfg.obs_near_field_m,
            "line_of_sight": cfg.obs_line_of_sight,
            "prev_action": cfg.obs_prev_action, "action_moment_scale": cfg.action_moment_scale,
            "action_repeat": cfg.action_repeat}


class RunningNorm:
    """Running mean/variance (Chan et al. parallel update), ``(x − mean)/sqrt(var + eps)`` clipped."""

    def __init__(self, dim: int, clip: float = 10.0, eps: float = 1e-8):
        self.mean = np.zeros(dim, dtype=np.float64)
        self.var = np.ones(dim, dtype=np.float64)
        self.count = eps            # SB3's convention: a tiny prior count, so the first update dominates
        self.clip, self.eps = clip, eps

    def update(self, x: np.ndarray) -> None:
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        b_mean, b_var, b_n = x.mean(axis=0), x.var(axis=0), x.shape[0]
        delta = b_mean - self.mean
        total = self.count + b_n
        self.mean = self.mean + delta * b_n / total
        m2 = self.var * self.count + b_var * b_n + delta ** 2 * self.count * b_n / total
        self.var, self.count = m2 / total, total

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return np.clip((x - self.mean) / np.sqrt(self.var + self.eps), -self.clip, self.clip)

    def state_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "var": self.var.tolist(), "count": float(self.count)}

    def load_state_dict(self, state: dict) -> None:
        mean, var = np.asarray(state["mean"], dtype=np.float64), np.asarray(state["var"], dtype=np.float64)
        if mean.shape != self.mean.shape or var.shape != self.var.shape:
            raise ValueError(f"RunningNorm state has dimension {mean.shape[0]}, expected {self.mean.shape[0]}")
        self.mean, self.var, self.count = mean, var, float(state["count"])


class ObservationBuilder:
    """Builds the scaled observation vector (float32) from the state the link reports."""

    def __init__(self, cfg: TaskConfig):
        self.cfg = cfg
        p, v, w = cfg.obs_pos_bound_m, cfg.obs_vel_bound_mps, cfg.obs_rate_bound_rad_s
        att = {"rotation": [1.0] * 9, "sincos": [1.0] * 6, "euler": [math.pi] * 3}[cfg.obs_attitude]
        near = [1.0] * 3 if cfg.obs_near_field_m > 0 else []
        los = [p, v, v] if cfg.obs_line_of_sight else []
        bound = [p] * 3 + near + los + [v] * 3 + att + [w] * 3 + ([1.0] * 3 if cfg.obs_prev_action else [])
        self.hi = np.array(bound, dtype=np.float64)
        self.lo = -self.hi
        self._span = self.hi - self.lo
        self.obs_dim = len(bound)
        self.running = RunningNorm(self.obs_dim, cfg.obs_running_clip) if cfg.obs_normalization == "running" else None
        self.update_stats = True    # running mode only: False freezes the statistics (evaluation)

    def features(self, ops, x, y, z, vx, vy, vz, phi, theta, psi, P, Q, R, target_ned, prev_action=None) -> list:
        """The unscaled features in SI units, in the layout of the module docstring, of one vehicle
        (floats, ``ops`` agent.mdp.rowmath.FLOATS) or of n (arrays of n, ARRAYS): NED position and
        velocity components, roll φ, pitch θ, yaw ψ (rad), body rates (rad/s), the target (3
        floats), the previous action's three components (NaN or None: none, zeros observed)."""
        cfg = self.cfg
        tx, ty, tz = target_ned
        ex, ey, ez = x - tx, y - ty, z - tz                  # relative position
        f = [ex, ey, ez]
        if cfg.obs_near_field_m > 0:
            f += [ops.tanh(ex / cfg.obs_near_field_m), ops.tanh(ey / cfg.obs_near_field_m),
                  ops.tanh(ez / cfg.obs_near_field_m)]
        if cfg.obs_line_of_sight:
            d = ops.sqrt(ex * ex + ey * ey + ez * ez)
            ux, uy, uz = (ops.divide_where(c, d, d > 0) for c in (ex, ey, ez))   # from the target to the vehicle
            along = vx * ux + vy * uy + vz * uz
            cx, cy, cz = vx - along * ux, vy - along * uy, vz - along * uz
            f += [d, -along, ops.sqrt(cx * cx + cy * cy + cz * cz)]
        f += [vx, vy, vz]
        if cfg.obs_attitude == "euler":
            f += [phi, theta, psi]
        else:
            sp, cp, st, ct, ss, cs = ops.sin(phi), ops.cos(phi), ops.sin(theta), ops.cos(theta), ops.sin(psi), ops.cos(psi)
            if cfg.obs_attitude == "rotation":
                # R = Rz(ψ) Ry(θ) Rx(φ), body FRD → NED (eq 3.25), row by row: sitl.frames.body_to_ned's terms
                spst, cpst = sp * st, cp * st
                f += [ct * cs, spst * cs - cp * ss, cpst * cs + sp * ss,
                      ct * ss, spst * ss + cp * cs, cpst * ss - sp * cs,
                      -st, sp * ct, cp * ct]
            else:
                f += [sp, cp, st, ct, ss, cs]
        f += [P, Q, R]
        if cfg.obs_prev_action:
            f += [0.0] * 3 if prev_action is None else [ops.where(a != a, 0.0, a) for a in prev_action]
        return f

    def raw_rows(self, pos_ned, vel_ned, euler, rates_PQR, target_ned, prev_action=None) -> np.ndarray:
        """:meth:`features` of n vehicles at once (n × obs_dim, float64): ``pos_ned``, ``vel_ned``,
        ``rates_PQR`` n × 3; ``euler`` n × 3 as (roll φ, pitch θ, yaw ψ), sitl.frames.Euler's field
        order; ``target_ned`` 3; ``prev_action`` n × 3, a row of NaN (or None for all) = none."""
        # one contiguous array per component: each function then runs one loop over the vehicles
        columns = np.ascontiguousarray(np.concatenate([np.asarray(m, dtype=np.float64).T for m in
                                                       (pos_ned, vel_ned, euler, rates_PQR)]))
        n = columns.shape[1]
        prev = np.zeros((3, n)) if prev_action is None else np.asarray(prev_action, dtype=np.float64).T
        f = self.features(ARRAYS, *columns, [float(c) for c in target_ned], tuple(prev))
        return np.ascontiguousarray(np.array(f, dtype=np.float64).T)

    def scale(self, x: np.ndarray) -> np.ndarray:
        """Raw features (n × obs_dim) scaled per ``obs_normalization``, float32; ``running`` updates
        its statistics with the n rows at once."""
        mode = self.cfg.obs_normalization
        if mode == "scale01":
            y = (x - self.lo) / self._span
        elif mode == "scale11":
            y = 2.0 * (x - self.lo) / self._span - 1.0
        else:
            if self.update_stats:
                self.running.update(x)
            y = self.running.normalize(x)
        return y.astype(np.float32)

    def build_rows(self, pos_ned, vel_ned, euler, rates_PQR, target_ned, prev_action=None) -> np.ndarray:
        """Observations of n vehicles for the networks (n × obs_dim, float32): :meth:`raw_rows`, scaled."""
        return self.scale(self.raw_rows(pos_ned, vel_ned, euler, rates_PQR, target_ned, prev_action))

    def build_one(self, x, y, z, vx, vy, vz, phi, theta, psi, P, Q, R, target_ned, prev_action=None) -> np.ndarray:
        """One vehicle's observation from floats (:meth:`features` on FLOATS), as a 1 × obs_dim row:
        the bits of its row in :meth:`build_rows`, without numpy's per-call cost."""
        return self.scale(np.array([self.features(FLOATS, x, y, z, vx, vy, vz, phi, theta, psi, P, Q, R,
                                                  target_ned, prev_action)], dtype=np.float64))

    def raw(self, pos_ned, vel_ned, euler, rates_PQR, target_ned, prev_action=None) -> np.ndarray:
        """:meth:`features` of one vehicle (obs_dim,), float64; ``euler`` a sitl.frames.Euler (roll φ,
        pitch θ, yaw ψ), e.g. ``State.euler``; ``prev_action`` None = none."""
        return np.array(self.features(FLOATS, *_floats(pos_ned, vel_ned, euler, rates_PQR), _floats(target_ned),
                                      None if prev_action is None else _floats(prev_action)), dtype=np.float64)

    def build(self, pos_ned, vel_ned, euler, rates_PQR, target_ned, prev_action=None) -> np.ndarray:
        """One vehicle's observation (obs_dim,), float32 (:meth:`build_one`)."""
        return self.build_one(*_floats(pos_ned, vel_ned, euler, rates_PQR), _floats(target_ned),
                              None if prev_action is None else _floats(prev_action))[0]

    def freeze(self) -> None:
        """Stop updating running statistics (evaluation, flying a trained policy)."""
        self.update_stats = False

    def state_dict(self) -> dict:
        """What a checkpoint must keep to rebuild the same observations (running statistics)."""
        return {"obs_dim": self.obs_dim, "running": self.running.state_dict() if self.running else None}

    def load_state_dict(self, state: dict) -> None:
        if state.get("obs_dim") != self.obs_dim:
            raise ValueError(f"observation state has obs_dim {state.get('obs_dim')}, expected {self.obs_dim}")
        if self.running is not None and state.get("running") is not None:
            self.running.load_state_dict(state["running"])


def _floats(*vectors) -> list[float]:
    """The components of 3-vectors (sequences or arrays) as one list of Python floats."""
    return [float(c) for v in vectors for c in v]
