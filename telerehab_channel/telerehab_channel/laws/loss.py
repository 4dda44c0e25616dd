"""Loss models of one channel direction: none, Bernoulli, Gilbert-Elliott;
``make_loss_model`` picks one by name. A random model owns the generator it is given."""
from __future__ import annotations

import math
from typing import Optional, Protocol

import numpy as np

from .errors import ChannelConfigError, check

__all__ = ["LossModel", "NoLoss", "BernoulliLoss", "GilbertElliottLoss", "make_loss_model",
           "LOSS_MODELS"]

LOSS_MODELS = ("none", "bernoulli", "gilbert_elliott")


def _prob(name: str, p: float) -> float:
    p = float(p)
    check(0.0 <= p <= 1.0, f"{name} must be a probability in [0, 1], got {p!r}")
    return p


class LossModel(Protocol):
    def lost(self) -> bool:
        """True when the next message is lost."""


class NoLoss:
    """Never loses a message."""

    def lost(self) -> bool:
        return False


class BernoulliLoss:
    """Each message is lost independently with probability p."""

    def __init__(self, p: float, rng: np.random.Generator):
        self.p = _prob("loss p", p)
        self.rng = rng

    def lost(self) -> bool:
        return bool(self.rng.random() < self.p)


class GilbertElliottLoss:
    """Two-state (good/bad) Markov loss: per message, lose with the state's probability, then
    move good->bad with p_good_to_bad, bad->good with p_bad_to_good.

    The first state is drawn from the stationary distribution, so the loss process is
    stationary from the first message. Two rng draws per message.
    """

    def __init__(self, p_good_to_bad: float, p_bad_to_good: float, loss_good: float,
                 loss_bad: float, rng: np.random.Generator):
        self.p_gb = _prob("p_good_to_bad", p_good_to_bad)
        self.p_bg = _prob("p_bad_to_good", p_bad_to_good)
        self.loss_good = _prob("loss_good", loss_good)
        self.loss_bad = _prob("loss_bad", loss_bad)
        self.rng = rng
        self.bad = bool(rng.random() < self.pi_bad)

    @property
    def pi_bad(self) -> float:
        """Stationary probability of the bad state (0 if the chain never moves)."""
        s = self.p_gb + self.p_bg
        return self.p_gb / s if s > 0.0 else 0.0

    @property
    def stationary_loss_rate(self) -> float:
        """pi_good * loss_good + pi_bad * loss_bad."""
        pb = self.pi_bad
        return (1.0 - pb) * self.loss_good + pb * self.loss_bad

    @property
    def mean_burst_length(self) -> float:
        """Mean length of a run of consecutive lost messages (stationary).

        = P(lost) / P(lost, next not lost); 1 / p_bad_to_good for the pure Gilbert model
        (loss_good = 0, loss_bad = 1); inf if a burst never ends, 0 if nothing is lost.
        """
        pb = self.pi_bad
        pg = 1.0 - pb
        lg, lb = self.loss_good, self.loss_bad
        keep_g = (1.0 - self.p_gb) * (1.0 - lg) + self.p_gb * (1.0 - lb)  # P(next kept | now good)
        keep_b = self.p_bg * (1.0 - lg) + (1.0 - self.p_bg) * (1.0 - lb)
        p_lost = pg * lg + pb * lb
        p_end = pg * lg * keep_g + pb * lb * keep_b
        if p_lost == 0.0:
            return 0.0
        return p_lost / p_end if p_end > 0.0 else math.inf

    def lost(self) -> bool:
        u_loss, u_move = self.rng.random(2)
        lost = bool(u_loss < (self.loss_bad if self.bad else self.loss_good))
        if self.bad:
            self.bad = not (u_move < self.p_bg)
        else:
            self.bad = bool(u_move < self.p_gb)
        return lost


def make_loss_model(kind: str, *, rate: float = 0.0, p_good_to_bad: float = 0.0,
                    p_bad_to_good: float = 1.0, loss_good: float = 0.0, loss_bad: float = 1.0,
                    rng: Optional[np.random.Generator] = None) -> LossModel:
    """Loss model from node parameters: 'none', 'bernoulli' (``rate``) or 'gilbert_elliott'.

    Raises ChannelConfigError on bad input.
    """
    if kind == "none":
        return NoLoss()
    check(rng is not None, f"loss model {kind!r} needs an rng")
    if kind == "bernoulli":
        return BernoulliLoss(rate, rng)
    if kind == "gilbert_elliott":
        return GilbertElliottLoss(p_good_to_bad, p_bad_to_good, loss_good, loss_bad, rng)
    raise ChannelConfigError(f"unknown loss model {kind!r}, expected one of {LOSS_MODELS}")
