"""aactool example plugin: registers the ``lot-sizing`` domain.

The entry point ``lot-sizing = "aac_lotsizing:domain"`` (group ``aactool.domains``, see
pyproject.toml) points at the :class:`aactool.domains.Domain` below. aactool loads it lazily
and only when asked, so keep module import cheap and side-effect free.
"""
from __future__ import annotations

from aactool.domains import Domain, DomainDefaults, Heuristic

from .env import LotSizingEnv

__version__ = "0.1.0"
__all__ = ["LotSizingEnv", "domain", "s_S", "s_S_torch"]


def s_S(params, obs):
    """(s,S): when the stock (obs[0]) is at or below s, order up to S; otherwise order nothing."""
    stock = float(obs[0])
    return [max(0.0, params["S"] - stock) if stock <= params["s"] else 0.0]


def s_S_torch(params, obs):
    """:func:`s_S` on a batch ``obs [B, 3]`` (float64), in tensor ops an export can trace:
    what ``aac train --anchor "(s,S)"`` needs to carry the rule into the exported policy."""
    import torch
    stock = obs[:, 0:1]
    return torch.where(stock <= params["s"], (params["S"] - stock).clamp(min=0.0), torch.zeros_like(stock))


domain = Domain(
    name="lot-sizing",
    description="Single-item stochastic lot sizing: seasonal Poisson demand, setup cost, "
                "lost sales, 52 weekly periods (aactool example plugin)",
    # any callable returning a gymnasium.Env; `--env-kwargs horizon=26` reaches it as kwargs
    make_env=LotSizingEnv,
    # training defaults for this domain; users override them with --set / --config
    defaults=DomainDefaults(k_max=4, epoch_steps=520, batch_size=128, eval_episodes=3,
                            reward_scale=0.01, population=8, warmup_steps=2_000),
    env_kwargs={},  # defaults merged under the user's --env-kwargs
    # what a user compares against: `aac baseline --domain lot-sizing --heuristic "(s,S)"`
    # (torch_policy: the same rule on tensors, so it can anchor training: --anchor "(s,S)")
    heuristics={"(s,S)": Heuristic(s_S, {"s": (0.0, 200.0), "S": (0.0, 400.0)},
                                   "reorder up to S when the stock falls to s", torch_policy=s_S_torch)},
)
