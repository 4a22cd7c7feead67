"""Learning from demonstrations: an extension of the learner (agent/learner/ddpg.py), off by default.

Transitions flown by another pilot (the PD baseline, ``agent-train --demo-episodes N``) are
stored with ``observe(..., demo=True, demo_action=a_pilot)``: the replay keeps an is_demo flag
per row and the demonstrator's own action (the behaviour-cloning target; the executed, possibly
noisy, action stays the critic's ``a``). Then, in the published forms:

* :meth:`DemoDDPG.pretrain` — DDPGfD's pre-training phase (Vecerik et al. 2017, "Leveraging
  demonstrations for deep RL on robotics problems with sparse rewards", §IV) in the
  behaviour-cloning form of Nair et al. 2018 ("Overcoming exploration in RL with
  demonstrations"): n steps, each one critic TD step (eq 2.30/2.31, target actor) on rows drawn
  from the whole replay and one behaviour-cloning step of the actor, MSE ‖μ(s) − a_demo‖² on
  demo rows, with its own Adam (``pretrain_lr``); the targets then become hard copies.
* ``demo_fraction`` — that fraction of every batch is drawn from the demo rows while any exist
  (the replay's own sampling, agent/learner/replay.py).
* ``bc_weight`` — Nair et al.'s actor loss (:meth:`DemoDDPG.actor_objective`): λ_BC · L_BC
  added to the policy term, L_BC the squared error to a_demo on the batch's demo rows *only
  where Q(s, a_demo) > Q(s, μ(s))* (their Q-filter, ``bc_q_filter``). λ_BC decays linearly to 0
  over ``bc_decay_updates`` actor updates. With ``bc_q_normalise`` the policy term is
  −Q/mean|Q| as in TD3+BC (Fujimoto & Gu 2021, λ = α/mean|Q(s, μ(s))|, held constant in the
  gradient), so λ_BC does not depend on the reward scale; Adam is invariant to a constant
  gradient scale, so once λ_BC reaches 0 this is eq 2.33 up to Adam's ε.
* ``actor_delay_updates`` — the first N updates after ``pretrain()`` train only the critic
  (handled by the learner's update schedule).

Measured on this task (agent/policies/README.md): cloning the PD pilot gives a policy that ties
PD; it is not how the shipped policy is trained.

Call sequence::

    agent = learner_class(cfg)(obs_dim, act_dim, cfg, seed)      # agent/learner/make.py
    agent.observe(obs, a_executed, r, next_obs, terminated, demo=True, demo_action=a_pilot)  # each demo step
    agent.pretrain()                # cfg.pretrain_updates steps (or pretrain(n)); before any maybe_update()
    ...the ordinary loop of agent/learner/ddpg.py...
"""
from __future__ import annotations

import torch

from agent.learner.ddpg import DDPG
from agent.learner.targets import soft_update


def demo_bc_loss(a_pi: torch.Tensor, a_demo: torch.Tensor, is_demo: torch.Tensor, q_demo: torch.Tensor | None = None,
                 q_pi: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Behaviour-cloning term of Nair et al. 2018 on a batch; returns (L_BC, rows cloned).

    L_BC = Σ_i ‖μ(s_i) − a_i‖² 1[Q(s_i, a_i) > Q(s_i, μ(s_i))] / N_D over the N_D demo rows i
    (squared error averaged over the action's components). Without ``q_demo``/``q_pi`` there is
    no Q-filter: every demo row is cloned. Only ``a_pi`` carries a gradient.
    """
    cloned = is_demo if q_demo is None else is_demo & (q_demo > q_pi).detach()
    err = torch.mean((a_pi - a_demo) ** 2, dim=-1)
    return torch.sum(err * cloned) / is_demo.sum().clamp(min=1), cloned


class DemoDDPG(DDPG):
    """The learner plus DDPGfD pre-training and the Q-filtered behaviour-cloning actor term (one seed)."""

    def __init__(self, obs_dim: int, act_dim: int, cfg, seed: int = 0, seeds=None):
        super().__init__(obs_dim, act_dim, cfg, seed, seeds)
        if self.K != 1:
            raise ValueError("learning from demonstrations trains one seed at a time")

    @property
    def current_bc_weight(self) -> float:
        """λ_BC now: ``bc_weight`` decaying linearly to 0 over ``bc_decay_updates`` actor updates."""
        c = self.cfg
        if c.bc_decay_updates == 0:
            return c.bc_weight
        actor_updates = max(0, (self.updates - self.rl_start_update - c.actor_delay_updates) // c.policy_delay)
        return c.bc_weight * max(0.0, 1.0 - actor_updates / c.bc_decay_updates)

    def actor_objective(self, b, a_pi, q_pi):
        c = self.cfg
        loss = -q_pi.mean(dim=1)
        if c.bc_weight <= 0:
            return loss, {}
        if c.bc_q_normalise:                               # TD3+BC: λ = 1/mean|Q|, not differentiated
            loss = loss / q_pi.abs().mean().detach().clamp(min=1e-6)
        obs, is_demo, demo_act = b["obs"], b["is_demo"], b["demo_act"]
        lam = self.current_bc_weight
        with torch.no_grad():
            q_demo = self.critic(obs, demo_act, first=True)[:, 0] if c.bc_q_filter else None
        bc, cloned = demo_bc_loss(a_pi, demo_act, is_demo, q_demo, q_pi if c.bc_q_filter else None)
        # bc_cloned: the share of the batch's demo rows the Q-filter let through
        share = cloned.sum().float() / is_demo.sum().clamp(min=1)
        return loss + lam * bc, {"bc_loss": bc.detach().reshape(1), "bc_weight": torch.tensor([lam]),
                                 "bc_cloned": share.reshape(1)}

    def pretrain(self, n_updates: int | None = None) -> dict:
        """Pre-train on the demonstrations (DDPGfD, Vecerik et al. 2017; Nair et al. 2018): ``n_updates``
        (default ``cfg.pretrain_updates``) steps of one critic TD step on rows from the whole replay
        (eq 2.30/2.31) and one behaviour-cloning step of the actor, MSE between μ(s) (after tanh)
        and a_demo on demo rows (Adam at ``pretrain_lr``); targets soft-updated as they go (eq 2.34)
        and hard-copied at the end. Call before the learner's own updates.
        Returns the final {"bc_loss", "critic_loss"} (NaN for 0 steps).
        """
        c = self.cfg
        n = c.pretrain_updates if n_updates is None else int(n_updates)
        if n < 0:
            raise ValueError(f"pretrain: n_updates must be >= 0, got {n}")
        demo = self.replay.demo_rows
        if len(demo) == 0:
            raise ValueError("pretrain: the replay buffer holds no demonstration rows (observe(..., demo=True))")
        rng = self.rngs["replay"]
        bc_opt = torch.optim.Adam(self.actor.parameters(), lr=c.pretrain_lr)
        bc = critic = float("nan")
        for _ in range(n):
            _, critic_loss = self.critic_step(self.sample(demo_fraction=0.0))
            d = demo[rng.integers(0, len(demo), size=c.batch_size)]
            obs, a_demo = torch.from_numpy(self.replay.obs[d])[None], torch.from_numpy(self.replay.demo_act[d])[None]
            bc_loss = torch.mean((self.actor(obs) - a_demo) ** 2)
            bc_opt.zero_grad(set_to_none=True)
            bc_loss.backward()
            bc_opt.step()
            soft_update(self.critic_target, self.critic, c.tau)
            soft_update(self.actor_target, self.actor, c.tau)
            bc, critic = bc_loss.item(), critic_loss.item()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.pretrain_steps += n
        self.rl_start_update = self.updates
        return {"bc_loss": bc, "critic_loss": critic}
