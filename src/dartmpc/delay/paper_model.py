"""A small stochastic model of the paper's measured computation times (CARLA racing runs).

Model (all times in s): a latent Gaussian AR(1) on the log scale,

    y_k = mu + phi (y_{k-1} - mu) + sigma sqrt(1 - phi^2) eps_k,   eps_k ~ N(0, 1),
    t_k = min(t_max, tick * max(1, round(exp(y_k) / tick))),

i.e. stationary log-normal with median exp(mu), lag-1 correlation phi, observed through the
simulator's 20 ms tick (rounded, at least one tick) and the 0.1 s clipping of the published
traces. :func:`fit_paper_model` fits (mu, sigma, phi) by the simulated method of moments
(common random numbers) to the pooled mean, standard deviation and within-trace lag-1
autocorrelation of the ``racing*.csv`` traces; ``scripts/fit_paper_delay_model.py`` reruns
the fit and prints the constants kept in :data:`PAPER_MODEL`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize


@dataclass(frozen=True)
class PaperDelayModel:
    """Parameters of the log-AR(1) + quantisation + clipping model (see module docstring)."""

    mu: float            # mean of the latent log computation time (log s)
    sigma: float         # stationary std of the latent log computation time
    phi: float           # lag-1 correlation of the latent AR(1), |phi| < 1
    tick: float = 0.02   # quantisation step (s): the simulator tick
    t_max: float = 0.1   # clipping level (s)

    def observe(self, y: np.ndarray | float) -> np.ndarray | float:
        """Map latent log time(s) ``y`` to observed computation time(s) (s)."""
        q = np.maximum(1.0, np.round(np.exp(y) / self.tick)) * self.tick
        return np.minimum(self.t_max, q)

    def simulate(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """A stationary sample path of ``n`` observed computation times (s)."""
        return self._path(rng.standard_normal(n))

    def _path(self, eps: np.ndarray) -> np.ndarray:
        from scipy.signal import lfilter

        innov = self.sigma * math.sqrt(1.0 - self.phi ** 2) * eps
        innov[0] = self.sigma * eps[0]          # start in the stationary distribution
        y = lfilter([1.0], [1.0, -self.phi], innov) + self.mu
        return np.asarray(self.observe(y), dtype=float)


#: Fitted to the 10 ``racing*.csv`` traces (2145 cycles; pooled mean 74.1 ms, std 19.2 ms,
#: p95 100 ms, within-trace lag-1 autocorrelation 0.435) by
#: ``scripts/fit_paper_delay_model.py`` (seed 0, 200 000 simulated cycles), rounded to 4 digits.
PAPER_MODEL = PaperDelayModel(mu=-2.6131, sigma=0.3042, phi=0.4946)


def trace_stats(seqs: Sequence[np.ndarray]) -> dict[str, float]:
    """Pooled ``mean``, ``std``, ``p95`` (s) and within-trace ``lag1`` autocorrelation.

    lag1 = sum_i sum_k d_ik d_i(k+1) / sum_i sum_k d_ik^2 with d_ik = t_ik - mean(t_i), i.e.
    each trace centred on its own mean (between-trace level differences do not count).
    """
    arrs = [np.asarray(s, dtype=float) for s in seqs]
    allv = np.concatenate(arrs)
    devs = [a - a.mean() for a in arrs]
    num = sum(float(np.sum(d[:-1] * d[1:])) for d in devs)
    den = sum(float(np.sum(d * d)) for d in devs)
    return {"mean": float(allv.mean()), "std": float(allv.std()),
            "p95": float(np.percentile(allv, 95)), "lag1": num / den if den > 0 else 0.0}


def fit_paper_model(seqs: Sequence[np.ndarray], *, n_sim: int = 200_000, seed: int = 0,
                    tick: float = 0.02, t_max: float = 0.1) -> PaperDelayModel:
    """Fit (mu, sigma, phi) so the model's mean, std and lag-1 match ``seqs`` (s)."""
    target = trace_stats(seqs)
    eps = np.random.default_rng(seed).standard_normal(n_sim)
    scale = np.array([target["mean"], target["std"], 0.1])

    def model(z: np.ndarray) -> PaperDelayModel:
        return PaperDelayModel(mu=float(z[0]), sigma=math.exp(z[1]), phi=math.tanh(z[2]),
                               tick=tick, t_max=t_max)

    def loss(z: np.ndarray) -> float:
        s = trace_stats([model(z)._path(eps.copy())])
        got = np.array([s["mean"], s["std"], s["lag1"]])
        want = np.array([target["mean"], target["std"], target["lag1"]])
        return float(np.sum(((got - want) / scale) ** 2))

    z0 = np.array([math.log(target["mean"]), math.log(0.3), math.atanh(target["lag1"])])
    res = minimize(loss, z0, method="Nelder-Mead",
                   options={"xatol": 1e-4, "fatol": 1e-10, "maxiter": 2000})
    return model(res.x)
