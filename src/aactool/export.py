"""A deployable policy: the (ensemble of) actors as ONE self-contained file, in ONNX (the
default: ONNX Runtime in C++, C#, Java, Python), ``torch.export`` (``.pt2``) or TorchScript.

:class:`EnsemblePolicy` holds the stacked actor weights of the chosen members and maps a RAW
env observation (``[obs_dim - 1]`` or ``[B, obs_dim - 1]``) and a persistence ``k`` to the
action in the env's own units:

    x      = [k, *obs]                                   (the persistence-aware state)
    a_i    = tanh(mu_i(x))                               (member i's deterministic action)
    a      = mean_i a_i                                  (the ensemble action, in [-1, 1])
    action = low + (a + 1) / 2 * (high - low)            (env units, float64)

A learned-k run's actors have one more action coordinate, which chooses the next k:
``k_next = 1 + round((a_last + 1) / 2 * (k_max - 1))``; its exports also return ``k_next``.

The ONNX and ``.pt2`` files take k as an explicit input: ``(obs [B, O] float32, k [B]
float32) -> action [B, A] float64`` (and ``k_next [B] int64`` for learned k). Every format
carries its model card inside (ONNX ``metadata_props['model_card']``, an extra file
``model_card.json`` otherwise) and beside it (``.json``). The caller repeats each action k times.
"""
from __future__ import annotations

import io
import json
import logging
import os
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
import torch
from torch import nn

from . import rundir as ckpt
from .rundir import TrainedPopulation, check_out_file, finite_or_none, load_population
from .errors import AacWarning, UsageError
from .population import MLPLayout

MODEL_CARD = "model_card.json"
FORMATS = {"onnx": ".onnx", "pt2": ".pt2", "torchscript": ".pt"}


class EnsemblePolicy(nn.Module):
    """Mean deterministic action of ``N`` stacked actors (any depth), rescaled to the env's bounds."""

    def __init__(self, actor: torch.Tensor, layout: MLPLayout, act_dim: int, low, high,
                 k_tuned: int, k_max: int, learned_k: bool = False):
        super().__init__()
        self.register_buffer("actor", actor.detach().to(torch.float32).clone().contiguous())  # [N, P]
        self.sizes = [int(x) for x in layout.sizes]
        self.members: int = int(actor.shape[0])
        self.obs_dim: int = self.sizes[0] - 1  # raw observation, without the k feature
        self.act_dim: int = int(act_dim)  # the policy's, with the k coordinate for learned k
        self.learned_k: bool = bool(learned_k)
        env_dim = self.act_dim - int(learned_k)
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float64).reshape(env_dim).clone())
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float64).reshape(env_dim).clone())
        self.env_act_dim: int = env_dim
        self.k_tuned: int = int(k_tuned)
        self.k_max: int = int(k_max)

    def _mean_action(self, x: torch.Tensor) -> torch.Tensor:
        """``x = [k, *obs]`` ``[B, obs_dim + 1]`` -> mean of tanh(mu_i(x)) ``[B, act_dim]``."""
        N, B = self.members, x.shape[0]
        h = x.unsqueeze(0).expand(N, B, self.sizes[0])
        off, last = 0, len(self.sizes) - 2
        for j in range(len(self.sizes) - 1):
            i, o = self.sizes[j], self.sizes[j + 1]
            w = self.actor[:, off:off + i * o].reshape(N, i, o)
            off += i * o
            b = self.actor[:, off:off + o].reshape(N, 1, o)
            off += o
            h = torch.baddbmm(b, h, w)
            if j < last:
                h = torch.relu(h)
        return torch.tanh(h[:, :, :self.act_dim]).mean(0)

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

    def _raw(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs
        if x.dim() == 1:
            x = x.unsqueeze(0)
        if x.dim() != 2 or x.shape[1] != self.obs_dim:
            raise ValueError("obs must have shape [obs_dim] or [B, obs_dim] (the raw env observation, "
                             "without k); see the model card for obs_dim")
        return x

    def _features(self, raw: torch.Tensor) -> torch.Tensor:
        """What the networks see of the raw observation (itself here; :class:`AnchoredPolicy`: more)."""
        return raw.to(torch.float32)

    def _state(self, obs: torch.Tensor, k: Optional[Union[int, float, torch.Tensor]]) -> torch.Tensor:
        x = self._features(self._raw(obs))
        return torch.cat([self._k_column(k, x.shape[0]), x], dim=1)  # [B, features + 1]

    def _to_env(self, a: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
        a = a[:, :self.env_act_dim].to(torch.float64).clamp(-1.0, 1.0)
        return self.low + (a + 1.0) * 0.5 * (self.high - self.low)

    def _next_k(self, a: torch.Tensor, k_col: torch.Tensor) -> torch.Tensor:
        if not self.learned_k:
            return k_col.reshape(-1).to(torch.int64)
        c = a[:, self.act_dim - 1].to(torch.float64).clamp(-1.0, 1.0)  # float64, as evaluation.k_of_action
        return (1.0 + torch.round((c + 1.0) * 0.5 * float(self.k_max - 1))).to(torch.int64)

    @torch.jit.export
    def normalized_action(self, obs: torch.Tensor,
                          k: Optional[Union[int, float, torch.Tensor]] = None) -> torch.Tensor:
        """Ensemble action in the policy's own [-1, 1] units (float32; env coordinates only)."""
        a = self._mean_action(self._state(obs, k))[:, :self.env_act_dim]
        return a.squeeze(0) if obs.dim() == 1 else a

    @torch.jit.export
    def next_k(self, obs: torch.Tensor, k: Optional[Union[int, float, torch.Tensor]] = None) -> torch.Tensor:
        """The k to repeat the action for: the policy's choice (learned k) or the k given."""
        x = self._state(obs, k)
        out = self._next_k(self._mean_action(x), x[:, 0])
        return out.squeeze(0) if obs.dim() == 1 else out

    def forward(self, obs: torch.Tensor,
                k: Optional[Union[int, float, torch.Tensor]] = None) -> torch.Tensor:
        """Action in env units (float64); ``k`` defaults to the k the policy was tuned for."""
        a = self._to_env(self._mean_action(self._state(obs, k)), self._raw(obs))
        return a.squeeze(0) if obs.dim() == 1 else a


class AnchoredPolicy(EnsemblePolicy):
    """An anchored or observation-scaled run's ensemble (:mod:`aactool.anchor`): the raw
    observation becomes the features the networks saw in training (the heuristic's proposal
    appended, scaled by the declared bounds), and the mean correction ``u`` becomes
    ``clip(heuristic(obs) + scale * u, low, high)``, all inside the one exported graph."""

    def __init__(self, actor: torch.Tensor, layout: MLPLayout, act_dim: int, low, high,
                 k_tuned: int, k_max: int, learned_k: bool, interface: nn.Module):
        super().__init__(actor, layout, act_dim, low, high, k_tuned, k_max, learned_k)
        self.interface = interface
        self.obs_dim = int(interface.raw_dim)

    def _features(self, raw: torch.Tensor) -> torch.Tensor:
        return self.interface.features(raw)

    def _to_env(self, a: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
        return self.interface.act(raw, a[:, :self.env_act_dim])


class ExplicitK(nn.Module):
    """The graph exported to ONNX and ``.pt2``: ``(obs [B, O] float32, k [B] float32) ->
    action [B, A] float64`` (and ``k_next [B] int64`` for learned k), without optional inputs."""

    def __init__(self, policy: EnsemblePolicy):
        super().__init__()
        self.policy = policy

    def forward(self, obs: torch.Tensor, k: torch.Tensor):
        k_col = k.to(torch.float32).reshape(-1, 1)
        a = self.policy._mean_action(torch.cat([k_col, self.policy._features(obs)], dim=1))
        action = self.policy._to_env(a, obs)
        if self.policy.learned_k:
            return action, self.policy._next_k(a, k_col)
        return action


def _example(policy: EnsemblePolicy, batch: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.zeros(batch, policy.obs_dim), torch.full([batch], float(policy.k_tuned))


def script(policy: EnsemblePolicy) -> torch.jit.ScriptModule:
    if isinstance(policy, AnchoredPolicy):
        raise UsageError("this run's policy maps the raw observation through its anchor or scaling in Python "
                         "torch code, which TorchScript cannot compile",
                         "export it with --format onnx (the default) or --format pt2")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch >= 2.9 deprecates TorchScript
        return torch.jit.script(policy)


def _torchscript_bytes(policy: EnsemblePolicy, card: dict[str, Any]) -> bytes:
    scripted = script(policy)
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.save(scripted, buf, _extra_files={MODEL_CARD: json.dumps(card, indent=2)})
    return buf.getvalue()


def _exported_program(policy: EnsemblePolicy):
    batch = torch.export.Dim("batch", min=1)
    return torch.export.export(ExplicitK(policy).eval(), _example(policy),
                               dynamic_shapes={"obs": {0: batch}, "k": {0: batch}})


def _pt2_bytes(policy: EnsemblePolicy, card: dict[str, Any]) -> bytes:
    buf = io.BytesIO()
    torch.export.save(_exported_program(policy), buf, extra_files={MODEL_CARD: json.dumps(card, indent=2)})
    return buf.getvalue()


def _onnx_bytes(policy: EnsemblePolicy, card: dict[str, Any]) -> bytes:
    try:
        import onnx
        import onnxscript  # noqa: F401  (torch's ONNX exporter needs it)
    except ImportError:
        raise UsageError("--format onnx needs the onnx and onnxscript packages",
                         "python -m pip install 'aactool[onnx]', or use --format pt2 / torchscript") from None
    outputs = ["action", "k_next"] if policy.learned_k else ["action"]
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # "torchvision is not installed" lines
    try:
        with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            path = os.path.join(tmp, "policy.onnx")
            prog = torch.onnx.export(ExplicitK(policy).eval(), _example(policy), dynamo=True, verbose=False,
                                     input_names=["obs", "k"], output_names=outputs,
                                     dynamic_shapes={"obs": {0: "batch"}, "k": {0: "batch"}})
            prog.save(path, external_data=False)
            model = onnx.load(path)
    finally:
        quiet.setLevel(level)
    _drop_source_locations(model)
    onnx.helper.set_model_props(model, {"model_card": json.dumps(card), "producer": "aactool"})
    onnx.checker.check_model(model)
    data = model.SerializeToString()
    _check_runs_in_onnxruntime(data, policy)
    return data


SOURCE_LOCATION_KEYS = ("pkg.torch.onnx.stack_trace",)
"""Node metadata torch's exporter writes that names the files of the exporting checkout (absolute
paths of this machine): dropped, so an exported policy carries no path of where it was made."""


def _drop_source_locations(model) -> None:
    """Remove the exporter's source locations (:data:`SOURCE_LOCATION_KEYS`, node doc strings) from
    every node of ``model``: its graph, the subgraphs of control-flow nodes, its functions. The
    computation is untouched."""
    def graphs(g):
        yield g
        for node in g.node:
            for attr in node.attribute:
                for sub in ([attr.g] if attr.HasField("g") else []) + list(attr.graphs):
                    yield from graphs(sub)

    nodes = [n for g in graphs(model.graph) for n in g.node] + [n for f in model.functions for n in f.node]
    for node in nodes:
        node.doc_string = ""
        kept = [p for p in node.metadata_props if p.key not in SOURCE_LOCATION_KEYS]
        del node.metadata_props[:]
        node.metadata_props.extend(kept)


def _check_runs_in_onnxruntime(data: bytes, policy: EnsemblePolicy) -> None:
    """Where onnxruntime is installed, the exported bytes must load and run in it: an anchor's
    heuristic can use an op that exports but that onnxruntime lacks a kernel for (Erf in float64)."""
    try:
        import onnxruntime as ort
    except ImportError:
        return
    obs, k = _example(policy)
    try:
        sess = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
        sess.run(None, {"obs": obs.numpy(), "k": k.numpy()})
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"the exported ONNX does not run in onnxruntime: {first}",
                         "write the anchor heuristic's torch_policy with ops onnxruntime has float64 kernels "
                         "for, or export with --format pt2") from None


def save(policy: EnsemblePolicy, card: dict[str, Any], format: str = "torchscript") -> bytes:
    """The exported file's bytes in ``format`` (onnx, pt2, torchscript), the model card inside."""
    return {"onnx": _onnx_bytes, "pt2": _pt2_bytes, "torchscript": _torchscript_bytes}[format](policy, card)


def load(path) -> tuple[Any, dict[str, Any]]:
    """Load an exported policy and its embedded model card: a TorchScript module, or the
    ``.pt2`` program's module (``(obs, k)`` explicit), or for ONNX an onnxruntime session."""
    path = str(path)
    if path.endswith(".onnx"):
        import onnxruntime as ort

        sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
        return sess, json.loads(sess.get_modelmeta().custom_metadata_map.get("model_card", "{}"))
    if path.endswith(".pt2"):
        extra = {MODEL_CARD: ""}
        prog = torch.export.load(path, extra_files=extra)
        return prog.module(), json.loads(extra[MODEL_CARD] or "{}")
    extra = {MODEL_CARD: ""}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        module = torch.jit.load(path, map_location="cpu", _extra_files=extra)
    raw = extra[MODEL_CARD]
    return module, json.loads(raw.decode() if isinstance(raw, bytes) else raw or "{}")


# ----------------------------------------------------------------------------- ensemble export
def build_policy(pop: TrainedPopulation, sel):
    """The :class:`aactool.export.EnsemblePolicy` for a selection, and its model card."""
    from . import __version__
    env = pop.make_env()
    try:
        iface = env.interface
        low, high = env.action_low, env.action_high
        inner_obs = env.inner_observation_space
        obs_low = np.asarray(inner_obs.low, np.float64).reshape(-1)
        obs_high = np.asarray(inner_obs.high, np.float64).reshape(-1)
    finally:
        env.close()
    alone = sel.kind == "anchor"
    if alone:  # the same graph, its correction zeroed: one all-zero actor gives u = 0 (and k_next = 1)
        k_tuned, actor = 1, torch.zeros(1, pop.actor.shape[1])
        if pop.learned_k:
            sizes = pop.layout.sizes
            actor[0, actor.shape[1] - sizes[-1] + pop.act_dim - 1] = -20.0  # tanh -> -1: k = 1
    else:
        k_tuned, actor = pop.own_k(sel.k_member), pop.actor[torch.as_tensor(sel.members, dtype=torch.long)]
    if iface is None:
        policy = EnsemblePolicy(actor, pop.layout, pop.act_dim, low, high, k_tuned, pop.k_max,
                                learned_k=pop.learned_k)
    else:
        policy = AnchoredPolicy(actor, pop.layout, pop.act_dim, low, high, k_tuned, pop.k_max,
                                pop.learned_k, iface.module())
    policy.eval()
    bound = lambda xs: [finite_or_none(x) for x in xs]  # noqa: E731  (null = unbounded)
    card = {
        "format": "aactool-policy", "format_version": 1, "aactool_version": __version__,
        "torch_version": torch.__version__, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "domain": pop.domain_name, "env_kwargs": pop.env_kwargs,
        "source_run": pop.path.name, "epoch": pop.epoch, "steps": pop.steps,
        "policy": sel.kind, "label": sel.label, "members": sel.members, "ensemble_size": len(sel.members),
        "best_member": pop.best, "k_tuned": k_tuned, "k_max": pop.k_max,
        "observation": {"dim": policy.obs_dim, "low": bound(obs_low), "high": bound(obs_high),
                        "note": "the raw env observation; the policy prepends k itself (network input [k, *obs])"
                        if iface is None else "the raw env observation; the policy scales it, appends the anchor's "
                        "proposal and prepends k itself (network input [k, *features(obs)])"},
        "persistence": {"argument": "k (int, float or tensor of one k per row; default k_tuned)",
                        "trained_range": [1, pop.k_max], "learned": pop.learned_k,
                        "meaning": "repeat each returned action k times in the env" if not pop.learned_k else
                                   "the policy chooses k: repeat the action k_next times, and pass k_next as the "
                                   "next decision's k"},
        "action": {"dim": pop.act_dim - int(pop.learned_k), "low": bound(low), "high": bound(high), "units": "env",
                   "dtype": "float64",
                   "how": "mean over members of tanh(mu_i([k, *obs])) in [-1, 1], rescaled to [low, high]"
                   if iface is None or not iface.anchored else
                   f"clip({iface.anchor}(obs; params), low, high): the anchor alone, its correction u held at 0 "
                   "(the learned policy's graph with an all-zero actor)" if alone else
                   f"clip({iface.anchor}(obs; params) + scale * u, low, high), u the mean over members of "
                   "tanh(mu_i([k, *features(obs)])) in [-1, 1]"},
        **({"interface": iface.spec()} if iface is not None else {}),
        "fitness": {str(i): finite_or_none(pop.fitness[i]) for i in sel.members},
        "hparams": [pop.member_card(i) for i in sel.members],
    }
    return policy, card


def chosen_selection(pop: TrainedPopulation, member=None, top: int | None = None,
                     validation_episodes: int | None = None):
    """What ``aac ensemble`` exports: ``member`` ``best``, ``ensemble`` (of the ``top`` N), ``anchor``
    or an index; None: for an anchored run the best of the three on its validation episodes
    (:mod:`aactool.validation`: the anchor unless the learned policy is ahead by 2 s.e.), else the
    ensemble. Returns (the selection, the validation or None)."""
    from .evaluation import Selection, select
    from .validation import is_anchored, load_or_validate
    name = None if member is None else str(member).strip().lower()
    if name not in (None, "best", "ensemble", "anchor") and top is not None:
        raise UsageError("--member and --top exclude each other",
                         "use --member i for one member, or --top N for the N fittest")
    if name in ("best", "anchor") and top is not None:
        raise UsageError(f"--top selects ensemble members; --member {name} exports no ensemble",
                         "drop --top, or use --member ensemble --top N")
    if name == "anchor" and not is_anchored(pop):
        raise UsageError(f"run {pop.path} has no anchor (it trained without --anchor)",
                         "use --member best, ensemble or a member index")
    val = None
    if name is None and is_anchored(pop) and top is None:
        val = load_or_validate(pop=pop, episodes=validation_episodes)
        name = val["choice"]["policy"]
    if name == "anchor":
        params = ", ".join(f"{k}={v:.4g}" for k, v in (pop.interface.get("params") or {}).items())
        return Selection("anchor", [], f"anchor {pop.interface['anchor']} ({params}) alone", pop.best), val
    if name in (None, "ensemble"):
        return select(pop, None, ensemble=True, top=top), val
    return select(pop, member, ensemble=False), val


_USAGE = {
    "onnx": "import onnxruntime as ort; s = ort.InferenceSession(PATH); "
            "outs = s.run(None, {'obs': obs.astype('float32'), 'k': k.astype('float32')})  "
            "# obs [B, obs_dim], k [B] -> action [B, act_dim] float64 (and k_next [B] int64 for learned k); "
            "card: s.get_modelmeta().custom_metadata_map['model_card']",
    "pt2": "import torch; policy = torch.export.load(PATH).module(); outs = policy(obs, k)  "
           "# obs [B, obs_dim] float32, k [B] float32 -> action [B, act_dim] float64 (and k_next for learned k)",
    "torchscript": "import torch; policy = torch.jit.load(PATH); action = policy(obs, k)  "
                   "# obs: [obs_dim] or [B, obs_dim]; repeat action k times; policy.next_k(obs, k) gives the k "
                   "to repeat it (the policy's choice for learned k); policy.normalized_action(obs, k): [-1, 1]",
}


def resolve_format(out: Path, format: str | None) -> str:
    """The export format: ``format``, else the one ``out``'s suffix names, else onnx."""
    by_suffix = {v: k for k, v in FORMATS.items()} | {".ts": "torchscript", ".torchscript": "torchscript"}
    if format is None:
        return by_suffix.get(out.suffix.lower(), "onnx")
    if format not in FORMATS:
        raise UsageError(f"unknown --format {format!r}", f"use one of: {', '.join(FORMATS)}")
    if out.suffix.lower() in by_suffix and by_suffix[out.suffix.lower()] != format:
        raise UsageError(f"--out {str(out)!r} has the suffix of {by_suffix[out.suffix.lower()]}, not of "
                         f"--format {format}", f"name it e.g. policy{FORMATS[format]}")
    return format


def export_policy(out: str | Path, run: str | Path | None = None, top: int | None = None,
                  member: int | str | None = None, pop: TrainedPopulation | None = None,
                  format: str | None = None, validation_episodes: int | None = None) -> dict[str, Any]:
    """Write the policy to ``out`` (``format``: onnx, pt2 or torchscript; default by ``out``'s
    suffix, else onnx) and the model card to ``out`` with ``.json``. ``member``: see
    :func:`chosen_selection` (default: an anchored run's validated choice, else the ensemble)."""
    out = Path(out)
    format = resolve_format(out, format)
    if out.suffix.lower() == ".json":
        raise UsageError(f"--out {str(out)!r} ends in .json, the model card's suffix",
                         "name the policy file e.g. policy.pt (the card goes to policy.json)")
    if out.is_dir():
        raise UsageError(f"--out {str(out)!r} is a directory", "pass a file name, e.g. --out policy.pt")
    check_out_file(out, "--out")
    pop = pop or load_population(run)
    sel, val = chosen_selection(pop, member, top, validation_episodes)
    if sel.dropped:
        warnings.warn(f"left members {', '.join(map(str, sel.dropped))} out (non-finite weights)", AacWarning,
                      stacklevel=2)
    policy, card = build_policy(pop, sel)
    if val is not None:  # why this one: the validation's choice and the three rows' statistics
        card["chosen_by"] = {"validation_episodes": val["episodes"], "seeds": val["seeds"], **val["choice"],
                             "rows": {n: {k: r[k] for k in ("label", "k", "mean", "se") if k in r}
                                      | ({"vs_anchor": r["vs_anchor"]} if "vs_anchor" in r else {})
                                      for n, r in val["rows"].items()}}
    card_path = out.with_suffix(".json")
    card["file"], card["export_format"], card["usage"] = out.name, format, _USAGE[format]
    data = save(policy, card, format)
    ckpt.atomic_write_bytes(out, data)
    ckpt.atomic_write_text(card_path, json.dumps(card, indent=2, allow_nan=False))
    return {"policy_file": str(out), "model_card": str(card_path), "bytes": len(data), "card": card,
            "dropped_members": sel.dropped, "format": format, "validation": val}
