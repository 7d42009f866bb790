"""A deployable policy: the (ensemble of) actors as ONE self-contained TorchScript file.

:class:`EnsemblePolicy` holds the stacked actor weights of the chosen members as buffers and
maps a RAW env observation (``[obs_dim - 1]`` or ``[B, obs_dim - 1]``) and a persistence ``k``
to the action in the env's own units:

    x      = [k, *obs]                                   (the persistence-aware state)
    a_i    = tanh(mu_i(x))                               (member i's deterministic action)
    a      = mean_i a_i                                  (the ensemble action, in [-1, 1])
    action = low + (a + 1) / 2 * (high - low)            (env units, float64)

The file loads with plain ``torch.jit.load`` - no aactool needed - and carries its model
card (``model_card.json``) as an extra file. The caller repeats each action ``k`` times.
"""
from __future__ import annotations

import io
import json
import time
import warnings
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
import torch
from torch import nn

from . import checkpoint as ckpt
from .checkpoint import TrainedPopulation, _num, load_population
from .errors import AacWarning, UsageError
from .population import MLPLayout, deterministic_action

MODEL_CARD = "model_card.json"


class EnsemblePolicy(nn.Module):
    """Mean deterministic action of ``N`` stacked actors, rescaled to the env's bounds."""

    def __init__(self, actor: torch.Tensor, layout: MLPLayout, act_dim: int, low, high,
                 k_tuned: int, k_max: int):
        super().__init__()
        layers = layout.layers(actor.detach().to(torch.float32))
        if len(layers) != 3:
            raise ValueError(f"expected an actor with 2 hidden layers, got {len(layers) - 1}")
        (w0, b0), (w1, b1), (w2, b2) = layers
        self.register_buffer("w0", w0.clone().contiguous())
        self.register_buffer("b0", b0.clone().contiguous())
        self.register_buffer("w1", w1.clone().contiguous())
        self.register_buffer("b1", b1.clone().contiguous())
        self.register_buffer("w2", w2.clone().contiguous())
        self.register_buffer("b2", b2.clone().contiguous())
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float64).reshape(act_dim).clone())
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float64).reshape(act_dim).clone())
        self.members: int = int(w0.shape[0])
        self.obs_dim: int = int(w0.shape[1]) - 1  # raw observation, without the k feature
        self.act_dim: int = int(act_dim)
        self.k_tuned: int = int(k_tuned)
        self.k_max: int = int(k_max)

    def _k_column(self, k: Optional[Union[int, float, torch.Tensor]], batch: int) -> torch.Tensor:
        if k is None:
            kt = torch.full([1], float(self.k_tuned), dtype=torch.float32)
        elif isinstance(k, torch.Tensor):
            kt = k.to(torch.float32).reshape(-1)
        else:
            kt = torch.full([1], float(k), dtype=torch.float32)
        if kt.numel() != 1 and kt.numel() != batch:
            raise ValueError("k must be a scalar or hold one value per observation row")
        if bool((kt < 1.0).any()):
            raise ValueError("the persistence k must be >= 1")
        return kt.reshape(-1, 1).expand(batch, 1)

    @torch.jit.export
    def normalized_action(self, obs: torch.Tensor,
                          k: Optional[Union[int, float, torch.Tensor]] = None) -> torch.Tensor:
        """Ensemble action in the policy's own [-1, 1] units (float32)."""
        single = obs.dim() == 1
        x = obs.to(torch.float32)
        if single:
            x = x.unsqueeze(0)
        if x.dim() != 2 or x.shape[1] != self.obs_dim:
            raise ValueError("obs must have shape [obs_dim] or [B, obs_dim] (the raw env observation, "
                             "without k); see the model card for obs_dim")
        B = x.shape[0]
        x = torch.cat([self._k_column(k, B), x], dim=1)  # [B, obs_dim + 1]
        h = x.unsqueeze(0).expand(self.members, B, self.obs_dim + 1)  # [N, B, in]
        h = torch.relu(torch.baddbmm(self.b0, h, self.w0))
        h = torch.relu(torch.baddbmm(self.b1, h, self.w1))
        out = torch.baddbmm(self.b2, h, self.w2)  # [N, B, 2*act]
        a = deterministic_action(out, self.act_dim).mean(0)  # [B, act]
        if single:
            a = a.squeeze(0)
        return a

    def forward(self, obs: torch.Tensor,
                k: Optional[Union[int, float, torch.Tensor]] = None) -> torch.Tensor:
        """Action in env units (float64); ``k`` defaults to the k the policy was tuned for."""
        a = self.normalized_action(obs, k).to(torch.float64).clamp(-1.0, 1.0)
        return self.low + (a + 1.0) * 0.5 * (self.high - self.low)


def script(policy: EnsemblePolicy) -> torch.jit.ScriptModule:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch >= 2.9 deprecates TorchScript
        return torch.jit.script(policy)


def save(policy: EnsemblePolicy, card: dict[str, Any]) -> bytes:
    """The TorchScript file's bytes, with the model card embedded as ``model_card.json``."""
    scripted = script(policy)
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.save(scripted, buf, _extra_files={MODEL_CARD: json.dumps(card, indent=2)})
    return buf.getvalue()


def load(path) -> tuple[torch.jit.ScriptModule, dict[str, Any]]:
    """Load an exported policy and its embedded model card (plain torch does the same)."""
    extra = {MODEL_CARD: ""}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    raw = extra[MODEL_CARD]
    return module, json.loads(raw.decode() if isinstance(raw, bytes) else raw or "{}")


# ----------------------------------------------------------------------------- ensemble export
def build_policy(pop: TrainedPopulation, sel):
    """The :class:`aactool.export.EnsemblePolicy` for a selection, and its model card."""
    from . import __version__
    env = pop.make_env()
    try:
        low, high = env.action_low, env.action_high
        inner_obs = env.inner_observation_space
        obs_low = np.asarray(inner_obs.low, np.float64).reshape(-1)
        obs_high = np.asarray(inner_obs.high, np.float64).reshape(-1)
    finally:
        env.close()
    k_tuned = pop.own_k(sel.k_member)
    idx = torch.as_tensor(sel.members, dtype=torch.long)
    policy = EnsemblePolicy(pop.actor[idx], pop.layout, pop.act_dim, low, high, k_tuned, pop.k_max)
    policy.eval()
    bound = lambda xs: [_num(x) for x in xs]  # noqa: E731  (null = unbounded)
    card = {
        "format": "aactool-policy", "format_version": 1, "aactool_version": __version__,
        "torch_version": torch.__version__, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "domain": pop.domain_name, "env_kwargs": pop.env_kwargs,
        "source_run": str(pop.path), "epoch": pop.epoch, "steps": pop.steps,
        "policy": sel.kind, "label": sel.label, "members": sel.members, "ensemble_size": len(sel.members),
        "best_member": pop.best, "k_tuned": k_tuned, "k_max": pop.k_max,
        "observation": {"dim": pop.obs_dim - 1, "low": bound(obs_low), "high": bound(obs_high),
                        "note": "the raw env observation; the policy prepends k itself (network input [k, *obs])"},
        "persistence": {"argument": "k (int, float or tensor of one k per row; default k_tuned)",
                        "trained_range": [1, pop.k_max],
                        "meaning": "repeat each returned action k times in the env"},
        "action": {"dim": pop.act_dim, "low": bound(low), "high": bound(high), "units": "env", "dtype": "float64",
                   "how": "mean over members of tanh(mu_i([k, *obs])) in [-1, 1], rescaled to [low, high]"},
        "fitness": {str(i): _num(pop.fitness[i]) for i in sel.members},
        "hparams": [pop.member_card(i) for i in sel.members],
        "usage": "import torch; policy = torch.jit.load(PATH); action = policy(obs, k)  "
                 "# obs: [obs_dim] or [B, obs_dim]; repeat action k times; "
                 "policy.normalized_action(obs, k) gives [-1, 1] units",
    }
    return policy, card


def export_policy(out: str | Path, run: str | Path | None = None, top: int | None = None,
                  member: int | None = None, pop: TrainedPopulation | None = None) -> dict[str, Any]:
    """Write the TorchScript policy to ``out`` and the model card to ``out`` with ``.json``."""
    out = Path(out)
    if out.suffix.lower() == ".json":
        raise UsageError(f"--out {str(out)!r} ends in .json, the model card's suffix",
                         "name the policy file e.g. policy.pt (the card goes to policy.json)")
    if out.exists() and out.is_dir():
        raise UsageError(f"--out {str(out)!r} is a directory", "pass a file name, e.g. --out policy.pt")
    if not out.parent.exists():
        raise UsageError(f"the directory of --out {str(out)!r} does not exist", "create it first")
    pop = pop or load_population(run)
    if pop.learned_k:
        raise UsageError(f"run {pop.path} learned its persistence as an action; exporting such a policy is not "
                         "supported yet", "evaluate it with `aac eval`")
    if member is not None and top is not None:
        raise UsageError("--member and --top exclude each other",
                         "use --member i for one member, or --top N for the N fittest")
    from .evaluation import select
    sel = select(pop, member, ensemble=False) if member is not None else select(pop, None, ensemble=True, top=top)
    if sel.dropped:
        warnings.warn(f"left members {', '.join(map(str, sel.dropped))} out (non-finite weights)", AacWarning,
                      stacklevel=2)
    policy, card = build_policy(pop, sel)
    card_path = out.with_suffix(".json")
    card["file"] = out.name
    data = save(policy, card)
    ckpt.atomic_write_bytes(out, data)
    ckpt.atomic_write_text(card_path, json.dumps(card, indent=2, allow_nan=False))
    return {"policy_file": str(out), "model_card": str(card_path), "bytes": len(data), "card": card,
            "dropped_members": sel.dropped}
