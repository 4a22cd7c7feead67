"""Exploration noise N added to μ(s) while training (eq 2.35): Ornstein-Uhlenbeck (eq 2.37,
Lillicrap's), uncorrelated Gaussian (Fujimoto's) and pink 1/f noise (Eberhard et al. 2023).
Each process draws from its own numpy Generator; ``state_dict`` lets a run resume it exactly."""
from __future__ import annotations

import numpy as np


class OUNoise:
    """Ornstein-Uhlenbeck process, eq 2.37: x ← x + θ(μ − x)dt + σ √dt ε, ε ~ N(0, I).

    Stepped once per control step; ``dt`` is in units of control steps (dt = 1 is Lillicrap's
    and the thesis's per-step process, whatever the control period; SB3's default dt = 0.01
    would make the correlation time 1/(θ dt) ≈ 667 steps). As an AR(1) process with
    a = 1 − θ dt its stationary mean is μ, its variance σ² dt / (1 − a²) = σ² / (2θ − θ² dt)
    (std 0.380 for θ 0.15, σ 0.2, dt 1) and its lag-1 autocorrelation a (0.85).
    Starts at μ; ``reset()`` returns it there (each episode, Algorithm 1).
    """

    def __init__(self, size: int, rng: np.random.Generator, theta: float = 0.15, sigma: float = 0.2,
                 mu: float = 0.0, dt: float = 1.0):
        self.theta, self.sigma, self.mu, self.dt = theta, sigma, mu, dt
        self.rng = rng
        self.x = np.full(size, mu, dtype=np.float64)

    def reset(self) -> None:
        self.x[:] = self.mu

    def __call__(self) -> np.ndarray:
        eps = self.rng.standard_normal(self.x.shape)
        self.x = self.x + self.theta * (self.mu - self.x) * self.dt + self.sigma * np.sqrt(self.dt) * eps
        return self.x.copy()

    def state_dict(self) -> dict:
        return {"x": self.x.tolist(), "sigma": self.sigma}

    def load_state_dict(self, state: dict) -> None:
        self.x, self.sigma = np.asarray(state["x"], dtype=np.float64), float(state["sigma"])


class GaussianNoise:
    """Uncorrelated N(0, σ²) per step (Fujimoto's DDPG/TD3 exploration)."""

    def __init__(self, size: int, rng: np.random.Generator, sigma: float = 0.1):
        self.size, self.sigma, self.rng = size, sigma, rng

    def reset(self) -> None:
        pass

    def __call__(self) -> np.ndarray:
        return self.sigma * self.rng.standard_normal(self.size)

    def state_dict(self) -> dict:
        return {"sigma": self.sigma}

    def load_state_dict(self, state: dict) -> None:
        self.sigma = float(state["sigma"])


class PinkNoise:
    """Pink (1/f) noise, σ times a unit-variance sequence per episode and action dimension whose
    power falls as 1/f (Eberhard et al. 2023, "Pink noise is all you need"): between white
    Gaussian noise (no memory) and a random walk, it holds a push for a while at every time scale
    up to the episode, so the behaviour tries *sustained* deviations (keep accelerating, keep
    tilting), which a one-step deviation of white noise cannot show the critic.

    A sequence of ``horizon`` steps is drawn at each ``reset()`` (and when one runs out) by
    spectral synthesis: complex Gaussian amplitudes scaled by f^(−1/2) (power ∝ 1/f), the lowest
    frequency 1/horizon, the zero frequency left out, inverse real FFT, then scaled to unit
    variance per dimension (exactly, over the sequence). ``horizon`` >= 4 (DDPGConfig.pink_horizon
    is validated so).
    """

    def __init__(self, size: int, rng: np.random.Generator, sigma: float = 0.1, horizon: int = 200):
        self.size, self.sigma, self.rng, self.horizon = size, sigma, rng, horizon
        self._seq = np.zeros((0, size))
        self._i = 0

    def _draw(self) -> np.ndarray:
        n = self.horizon
        f = np.fft.rfftfreq(n)[1:]                         # 1/n ... 1/2 (cycles per step)
        amp = f ** -0.5
        spec = amp[:, None] * (self.rng.standard_normal((len(f), self.size))
                               + 1j * self.rng.standard_normal((len(f), self.size)))
        x = np.fft.irfft(np.vstack([np.zeros((1, self.size)), spec]), n=n, axis=0)
        x -= x.mean(axis=0)
        return x / x.std(axis=0)

    def reset(self) -> None:
        self._seq, self._i = self._draw(), 0

    def __call__(self) -> np.ndarray:
        if self._i >= len(self._seq):
            self.reset()
        x = self._seq[self._i]
        self._i += 1
        return self.sigma * x

    def state_dict(self) -> dict:
        return {"sigma": self.sigma, "seq": self._seq.tolist(), "i": self._i}

    def load_state_dict(self, state: dict) -> None:
        self.sigma = float(state["sigma"])
        self._seq = np.asarray(state.get("seq", []), dtype=np.float64).reshape(-1, self.size)
        self._i = int(state.get("i", 0))
