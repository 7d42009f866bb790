"""Run configuration and the hyperparameter search space, with validation.

Precedence (lowest first): built-in defaults <- the domain's defaults <- a YAML file <-
``--set key=value`` flags <- explicit CLI flags. :func:`resolve_config` does the merging and
validates everything before any work starts; every problem is a :class:`ConfigError` naming
the field and value and saying how to fix it. The layers themselves are read from text (a YAML
file, ``--set`` and ``key=value`` flags) by :mod:`aactool.config_layers`.
"""
from __future__ import annotations

import dataclasses
import difflib
import functools
import math
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping, get_args, get_origin, get_type_hints

from .errors import ConfigError
from .schedules import parse_duration  # noqa: F401  (re-exported: a config field's check)

HPARAMS = ("a", "c", "k", "g", "h")
INTEGER_HPARAMS = ("a", "c", "k")


def gamma_of(g: float) -> float:
    """The paper's discount parameterization: gamma = 1 - exp(g)."""
    return 1.0 - math.exp(g)


def target_entropy_of(h: float, act_dim: int) -> float:
    """Target entropy H = h * (-|A|)."""
    return h * -float(act_dim)


@dataclass(frozen=True)
class HParamRange:
    """One searched hyperparameter: sampled in [min, max], perturbed by up to delta."""

    min: float
    max: float
    delta: float


def default_search_space(k_max: int) -> dict[str, HParamRange]:
    """Table "search-range" of the paper (Appendix C)."""
    return {
        "a": HParamRange(1, 10, 2),  # actor updates per step
        "c": HParamRange(1, 40, 5),  # critic updates per step
        "k": HParamRange(1, k_max, 2),  # action persistence
        "g": HParamRange(-6.5, -1.0, 0.5),  # gamma = 1 - exp(g)
        "h": HParamRange(0.25, 1.75, 0.25),  # target entropy = h * -|A|
    }


def search_space_of(k_max: int, overrides: Mapping[str, Mapping[str, float]] | None = None) -> dict[str, HParamRange]:
    """The paper's ranges for this k_max with a config's ``search_space`` overrides applied."""
    base = default_search_space(k_max)
    for key, over in (overrides or {}).items():
        base[key] = HParamRange(**{**dataclasses.asdict(base[key]), **over})
    return base


# Choices: each a Literal, read by the validator (and by the learner's own check)
Algo = Literal["aac", "sac", "k-sac", "sr-sac", "rand-sac"]
SrAnchor = Literal["step", "none"]
LogStdBound = Literal["clamp", "tanh"]
WeightInit = Literal["linear", "orthogonal"]
AlphaGrad = Literal["log-alpha", "alpha"]
ActorBatch = Literal["fresh", "shared"]
AnchorForm = Literal["additive", "relative"]
Precision = Literal["fp32", "bf16", "auto"]
KSchedule = Literal["evolved", "fixed", "incremental", "sampled", "delayed-sampled", "learned"]
CriticSchedule = Literal["fixed", "loss-ratio"]
ObsScaling = Literal["none", "bounds", "measured"]
RewardNormalization = Literal["none", "episode"]


def choices_of(cls) -> dict[str, tuple[str, ...]]:
    """The Literal-typed fields of a dataclass and their allowed values."""
    return {name: get_args(hint) for name, hint in get_type_hints(cls).items() if get_origin(hint) is Literal}


def check_choices(obj) -> None:
    """Reject a dataclass instance whose Literal-typed fields hold other values."""
    for name, allowed in choices_of(type(obj)).items():
        value = getattr(obj, name)
        if value not in allowed:
            raise ConfigError(f"config field {name!r} is {value!r}", f"choose one of {', '.join(allowed)}")


@dataclass
class LearnerConfig:
    """The population learner's settings (aactool.learner.PopulationLearner). RunConfig extends
    it, so each field is declared once and a run config is a learner config."""

    hidden: int = 256
    """Width of the two hidden layers of actor and critics."""
    actor_lr: float = 3e-4
    """Actor learning rate (Adam)."""
    critic_lr: float = 3e-4
    """Critic learning rate (Adam)."""
    alpha_lr: float = 1e-4
    """Temperature learning rate (Adam, betas alpha_beta1, 0.999)."""
    init_alpha: float = 0.1
    """Initial SAC temperature."""
    alpha_beta1: float = 0.5
    """The temperature's Adam beta1 (beta2 0.999): 0.5, the published code's; 0.9, Adam's default
    (Stable-Baselines3's)."""
    actor_batch: ActorBatch = "fresh"
    """Which replay batch the actor+alpha update j of a step uses: fresh (its own draw, the
    paper: each update on a fresh batch), or shared (the batch of the step's critic update j, as
    Stable-Baselines3's SAC does; a fresh one where a member makes more actor than critic updates)."""
    sr_anchor: SrAnchor = "step"
    """'step': self-regularizer anchored at the start of each step; 'none': the published code."""
    log_std_bound: LogStdBound = "clamp"
    """How the actor's log-std is held in [-10, 2]: clamp (the paper's text), or tanh (the
    published code: -10 + 6 (tanh(x) + 1), smooth, so its gradient never vanishes at a bound)."""
    weight_init: WeightInit = "linear"
    """Network init: linear (nn.Linear's default, U(+-1/sqrt(fan_in)) for weights and biases), or
    orthogonal (orthogonal weights of gain 1, zero biases: the published code)."""
    alpha_grad: AlphaGrad = "log-alpha"
    """Temperature loss: log-alpha (-log(alpha) (log pi + H), whose gradient in log alpha is
    -(log pi + H)), or alpha (-alpha (log pi + H), the published code: alpha times that)."""
    correction_penalty: float = 0.0
    """Weight of a penalty on the actor's mean action, lambda * mean ||tanh(mu)||^2, added to the
    actor loss (in the critic's reward-scaled units). With ``--anchor`` the mean action is the
    correction, so this holds each member at the heuristic unless its critic's gain outweighs the
    penalty; 0 (the paper) leaves the actor loss unchanged."""
    target_tau: float | None = None
    """Polyak rate for target critics; null = no target networks (AAC)."""
    target_delay: int = 2
    """Critic updates between target-network updates (when target_tau is set)."""
    member_chunk: int | None = None
    """Members per batched block; null = sized from chunk_bytes."""
    chunk_bytes: float = 4 * 2**20
    """Target size of one block's hidden activation when member_chunk is null (inf = no blocks);
    ~4 MiB measured best on a 2-core AVX-512 CPU at the newsvendor and the DMC shape."""
    device: str = "cpu"
    """cpu | cuda (or cuda:N); a run config also takes auto."""
    precision: Precision = "fp32"
    """fp32, bf16 (matmuls on bf16 working copies of the weights; fp32 masters and Adam), or
    auto: fp32 (bf16 learned worse than fp32 on DMC; docs/guides/precision.md)."""
    cuda_graphs: bool = True
    """On CUDA: capture the planned training step as a CUDA graph per plan and replay it (false: eager)."""


@dataclass
class RunConfig(LearnerConfig):
    """Everything a run needs: the learner's fields (LearnerConfig) and the run's own. Field
    docstrings double as documentation of the YAML keys and as --help."""

    domain: str = ""
    """Domain name (`aac domains`), gym:<id>, or <module>:<callable>."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for the domain's make_env."""
    algo: Algo = "aac"
    """aac | sac | k-sac | sr-sac | rand-sac (the baselines are presets of the same engine)."""
    paper: bool = False
    """true: the paper's Appendix-D values where aactool's measured defaults differ (the SAC
    presets' alpha_lr 1e-4, not 3e-4, and target_delay 2, not 1: docs/results/sac-reference.md)."""
    total_steps: int = 500_000
    """Transitions collected by the whole population (the paper's step accounting)."""
    population: int | None = None
    """Population size M (domain default when unset)."""
    epoch_steps: int | None = None
    """Training steps per evolutionary epoch."""
    batch_size: int | None = None
    """Replay batch per member update."""
    eval_episodes: int | None = None
    """Episodes per member per fitness evaluation."""
    common_eval_seeds: bool = True
    """Evaluate every member on the same episode seeds in an epoch (common random numbers), so
    fitness differences are policy differences, not the luck of the draw."""
    warmup_steps: int | None = None
    """Random transitions before learning, split evenly over k = 1..k_max."""
    reward_scale: float | None = None
    """Reward multiplier for learning; reported returns stay in the env's units."""
    reward_normalization: RewardNormalization = "none"
    """episode: the learner's rewards are also divided by the domain's scale of each episode
    (its reward_normalizer at the episode's first observation), so that episodes whose returns
    differ by orders of magnitude weigh alike in the critic's loss; none: reward_scale alone."""
    k_max: int | None = None
    """Largest action persistence searched."""
    anchor: str = "none"
    """none, or the name of one of the domain's heuristics (e.g. base-stock): every member's
    action is then clip(heuristic(obs; anchor_params) + anchor_scale * u, the env's bounds) (or
    relative to it: anchor_form), u in
    [-1, 1] the squashed policy output, starting from u = 0, and the networks also see the
    heuristic's proposed action (aactool.anchor)."""
    anchor_params: dict[str, float] = field(default_factory=dict)
    """The anchored heuristic's parameters (empty: tuned by CMA-ES when the run starts, as
    `aac baseline` tunes them); `--anchor-params FILE` takes them from an `aac baseline` JSON."""
    anchor_scale: float | None = None
    """How far the learned correction may move the heuristic's action: in env units (anchor_form
    additive; null: the heuristic's own residual_scale, else a tenth of each action dimension's
    range), or as a fraction of that action (relative; null: 1)."""
    anchor_form: AnchorForm = "additive"
    """How the learned correction u in [-1, 1] moves the heuristic's action h: additive,
    h + anchor_scale * u (anchor_scale in env units); or relative, h * (1 + anchor_scale * u)
    (anchor_scale a fraction of h, 1 when unset: u = -1 orders nothing, u = 1 twice the rule).
    Either starts at u = 0, the heuristic itself."""
    anchor_source: dict[str, Any] = field(default_factory=dict)
    """Where anchor_params came from (the tuning record, or the baseline file); written by
    `aac train`, shown by `aac eval` and `aac report`."""
    obs_scaling: ObsScaling = "none"
    """What the networks see: none (raw observations); bounds (each feature mapped from the env's
    declared bounds to [-1, 1]; features without finite bounds stay raw); or measured (each feature
    standardized by its mean and std over states the anchored heuristic visits, or uniformly
    random actions without an anchor, measured once when the run starts: obs_stats)."""
    obs_stats: dict[str, Any] = field(default_factory=dict)
    """obs_scaling measured: the features' center and half-width (mean and std) and how they
    were measured; written by `aac train` when the run starts, then fixed for the whole run."""
    buffer_size: int = 2_000_000
    """Replay capacity (transitions); oldest overwritten."""
    elite_fraction: float = 0.2
    """Fraction of the population that is elite (copied) and that is replaced."""
    search_space: dict[str, dict[str, float]] = field(default_factory=dict)
    """Overrides of the search ranges, e.g. {c: {min: 1, max: 20, delta: 4}}."""
    fixed_hparams: dict[str, float] = field(default_factory=dict)
    """Hyperparameters held fixed (not sampled, not evolved), e.g. {k: 1} for SAC."""
    evolve: bool = True
    """Run truncation selection at the end of each epoch."""
    k_schedule: KSchedule = "evolved"
    """evolved | fixed | incremental | sampled | delayed-sampled | learned (k-SAC schedules,
    Appendix B; learned: k is an extra action dimension the policy outputs)."""
    critic_schedule: CriticSchedule = "fixed"
    """fixed: c critic updates per step; loss-ratio: SR-SAC's GRAC rule (repeat on one batch
    until the loss falls below beta x its initial value, beta from loss_ratio_start to _end)."""
    loss_ratio_start: float = 0.7
    loss_ratio_end: float = 0.9
    max_critic_updates: int = 20
    """Cap on critic updates per step under the loss-ratio rule."""
    eval_all_k: bool = False
    """Evaluate every member at every k = 1..k_max and take the best as fitness (k-SAC)."""
    device: str = "auto"
    """auto | cpu | cuda (or cuda:N)."""
    precision: Precision = "auto"
    """auto (fp32: bf16 learned worse than fp32 on DMC, docs/guides/precision.md; config.yaml
    records it), fp32, or bf16 (matmuls on bf16 working copies of the weights; fp32 masters and
    Adam; ~2x faster where the CPU has AMX or avx512_bf16)."""
    threads: int | None = None
    """Torch threads for the run (null: the cores torch sees). A resume uses the same count,
    which bit-exact resume needs (GEMMs split their sums by thread)."""
    seed: int = 0
    checkpoint_every: int = 1
    """Epochs between checkpoints."""
    init_from: str | None = None
    """Warm start: a run directory whose last population (weights, Adam moments, alpha and
    hparams, from its checkpoint) this run starts from, with a fresh buffer and fresh epochs."""
    time_budget: str | None = None
    """Train for this much wall time instead of total_steps, e.g. 90m, 2h, 5400s: after each
    epoch the trainer fits the number of epochs to the time left, ending at an epoch boundary."""
    checkpoint_seconds: float = 600.0
    """Also checkpoint when this much wall time passed since the last one."""
    runs_root: str = "runs"
    run_dir: str | None = None
    ray: dict[str, Any] = field(default_factory=dict)
    """Ray grids (`--ray`): cpus_per_trial (default 1), gpus_per_trial (default 0, fractions
    share a GPU), storage_path (Tune's own files; default GROUP/ray). A sharded population
    (`--shards S --ray ADDR`): shards, address, cpus_per_shard (1), gpus_per_shard (0)."""

    def space(self) -> dict[str, HParamRange]:
        return search_space_of(int(self.k_max or 1), self.search_space)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_FIELDS = {f.name: f for f in dataclasses.fields(RunConfig)}
_CHOICES = choices_of(RunConfig)
_POSITIVE_INT = ("threads", "total_steps", "population", "epoch_steps", "batch_size", "eval_episodes", "k_max",
                 "buffer_size", "hidden", "target_delay", "checkpoint_every", "max_critic_updates", "member_chunk")
_NONNEG_INT = ("warmup_steps", "seed")
_POSITIVE_FLOAT = ("actor_lr", "critic_lr", "alpha_lr", "init_alpha", "checkpoint_seconds", "chunk_bytes")


def _suggest(key: str, options) -> str:
    close = difflib.get_close_matches(key, list(options), n=3)
    return f"did you mean {', '.join(close)}?" if close else f"valid keys: {', '.join(sorted(options))}"


def _coerce(name: str, value: Any) -> Any:
    """Check/convert one value's type. Accepts ints for floats; rejects bools for numbers."""
    f = _FIELDS[name]
    t = f.type if isinstance(f.type, str) else str(f.type)
    optional = "None" in t
    if value is None:
        if optional:
            return None
        raise ConfigError(f"config field {name!r} may not be null", f"give {name} a value")
    def bad(kind):
        return ConfigError(f"config field {name!r} must be {kind}, got {value!r} ({type(value).__name__})",
                           f"set {name} to {kind}")
    if t.startswith("int"):
        if isinstance(value, bool):
            raise bad("an integer")
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if not isinstance(value, int):
            raise bad("an integer")
        return value
    if t.startswith("float"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("a number")
        if not math.isfinite(float(value)):
            raise bad("a finite number")
        return float(value)
    if t.startswith("bool"):
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if t.startswith("str"):
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if t.startswith("dict"):
        if not isinstance(value, Mapping):
            raise bad("a mapping")
        if not all(isinstance(k, str) for k in value):
            raise bad("a mapping with string keys")
        return dict(value)
    return value


def validate_search_space(space: Mapping[str, HParamRange], k_max: int) -> None:
    for key, r in space.items():
        if r.min > r.max:
            raise ConfigError(f"search range {key}: min {r.min} > max {r.max}", f"swap or fix {key}.min / {key}.max")
        if not r.delta > 0:
            raise ConfigError(f"search range {key}: delta {r.delta} must be > 0", f"set {key}.delta to a positive value")
        if key in INTEGER_HPARAMS and r.min < 1:
            raise ConfigError(f"search range {key}: min {r.min} must be >= 1", f"{key} counts something; use min >= 1")
        if key in INTEGER_HPARAMS and math.ceil(r.min) > math.floor(r.max):
            raise ConfigError(f"search range {key}: [{r.min}, {r.max}] holds no integer", f"widen {key}'s range")
    if space["g"].max >= 0:
        raise ConfigError(f"search range g: max {space['g'].max} must be < 0 (gamma = 1 - exp(g) > 0)",
                          "use g in e.g. [-6.5, -1]")
    if space["k"].max > k_max:
        raise ConfigError(f"search range k: max {space['k'].max} exceeds k_max {k_max}",
                          "raise k_max or lower search_space.k.max")


def _validate_space_overrides(raw: Any) -> dict[str, dict[str, float]]:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"search_space must be a mapping, got {raw!r}", "e.g. search_space: {c: {max: 20}}")
    out: dict[str, dict[str, float]] = {}
    for key, over in raw.items():
        if key not in HPARAMS:
            raise ConfigError(f"unknown search_space key {key!r}", _suggest(str(key), HPARAMS))
        if not isinstance(over, Mapping):
            raise ConfigError(f"search_space.{key} must be a mapping of min/max/delta, got {over!r}",
                              f"e.g. search_space: {{{key}: {{min: 1, max: 5}}}}")
        clean = {}
        for sub, v in over.items():
            if sub not in ("min", "max", "delta"):
                raise ConfigError(f"unknown search_space.{key} key {sub!r}", _suggest(str(sub), ("min", "max", "delta")))
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise ConfigError(f"search_space.{key}.{sub} must be a finite number, got {v!r}",
                                  f"set search_space.{key}.{sub} to a number")
            clean[sub] = float(v)
        out[str(key)] = clean
    return out


def _validate_fixed(raw: Any, space: Mapping[str, HParamRange]) -> dict[str, float]:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"fixed_hparams must be a mapping, got {raw!r}", "e.g. fixed_hparams: {k: 1}")
    out = {}
    for key, v in raw.items():
        if key not in HPARAMS:
            raise ConfigError(f"unknown fixed_hparams key {key!r}", _suggest(str(key), HPARAMS))
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise ConfigError(f"fixed_hparams.{key} must be a finite number, got {v!r}", f"set {key} to a number")
        if key in INTEGER_HPARAMS and not float(v).is_integer():
            raise ConfigError(f"fixed_hparams.{key} must be an integer, got {v!r}", f"use a whole number for {key}")
        if key in ("a", "c", "k") and v < 1:
            raise ConfigError(f"fixed_hparams.{key} must be >= 1, got {v!r}", f"use {key} >= 1")
        if key == "g" and v >= 0:
            raise ConfigError(f"fixed_hparams.g must be < 0 (gamma = 1 - exp(g)), got {v!r}", "gamma 0.99 is g = -4.605")
        out[str(key)] = float(v)
    return out


def validate_mapping(raw: Mapping[str, Any]) -> dict[str, Any]:
    """Check keys and types of a (partial) config mapping; returns the coerced mapping."""
    if not isinstance(raw, Mapping):
        raise ConfigError(f"a config must be a mapping of keys to values, got {type(raw).__name__}",
                          "write the YAML as `key: value` lines")
    out: dict[str, Any] = {}
    for key, value in raw.items():
        if not isinstance(key, str) or key not in _FIELDS:
            raise ConfigError(f"unknown config key {key!r}", _suggest(str(key), _FIELDS))
        if key == "search_space":
            out[key] = _validate_space_overrides(value)
            continue
        value = _coerce(key, value)
        if key in _CHOICES and value is not None and value not in _CHOICES[key]:
            raise ConfigError(f"config field {key!r} is {value!r}", f"choose one of {', '.join(_CHOICES[key])}")
        if value is not None:
            if key in _POSITIVE_INT and value < 1:
                raise ConfigError(f"config field {key!r} must be >= 1, got {value}", f"set {key} to a positive integer")
            if key in _NONNEG_INT and value < 0:
                raise ConfigError(f"config field {key!r} must be >= 0, got {value}", f"set {key} to 0 or more")
            if key in _POSITIVE_FLOAT and not value > 0:
                raise ConfigError(f"config field {key!r} must be > 0, got {value}", f"set {key} to a positive number")
        if key == "reward_scale" and value is not None and value == 0:
            raise ConfigError("config field 'reward_scale' must be non-zero, got 0", "use e.g. 1.0")
        if key == "elite_fraction" and not 0 < value <= 0.5:
            raise ConfigError(f"config field 'elite_fraction' must be in (0, 0.5], got {value}", "the paper uses 0.2")
        if key in ("loss_ratio_start", "loss_ratio_end", "alpha_beta1") and not 0 < value < 1:
            raise ConfigError(f"config field {key!r} must be in (0, 1), got {value}",
                              "GRAC uses 0.7 -> 0.9" if key != "alpha_beta1" else "e.g. 0.5 (the paper) or 0.9 (Adam's)")
        if key == "time_budget" and value is not None:
            parse_duration(value)
        if key == "correction_penalty" and not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"config field 'correction_penalty' must be >= 0, got {value}",
                              "use 0 (off) or e.g. 0.1")
        if key == "target_tau" and value is not None and not 0 < value <= 1:
            raise ConfigError(f"config field 'target_tau' must be in (0, 1], got {value}", "the literature uses 0.005")
        out[key] = value
    return out


def _deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) and k in ("search_space",):
            merged = dict(out[k])
            for kk, vv in v.items():
                merged[kk] = {**merged.get(kk, {}), **vv} if isinstance(vv, Mapping) else vv
            out[k] = merged
        elif isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = {**out[k], **v}
        else:
            out[k] = v
    return out


def resolve_config(layers: list[Mapping[str, Any]], domain_defaults: Mapping[str, Any] | None = None,
                   preset: Mapping[str, Any] | None = None) -> RunConfig:
    """Merge built-in <- domain defaults <- algo preset <- layers (YAML, --set, flags); validate."""
    merged: dict[str, Any] = {}
    for layer in [domain_defaults or {}, preset or {}, *layers]:
        merged = _deep_merge(merged, validate_mapping(layer))
    cfg = RunConfig(**merged)
    return finalize(cfg)


RAY_KEYS = {"cpus_per_trial": 1.0, "gpus_per_trial": 0.0, "storage_path": None,
            "shards": 1, "address": None, "cpus_per_shard": 1.0, "gpus_per_shard": 0.0}


def _validate_ray(ray: Mapping[str, Any]) -> None:
    for key, value in ray.items():
        if key not in RAY_KEYS:
            raise ConfigError(f"unknown config field 'ray.{key}'", _suggest(key, RAY_KEYS))
        if key in ("storage_path", "address"):
            if not isinstance(value, str) or not value:
                raise ConfigError(f"config field 'ray.{key}' must be a {'path' if key == 'storage_path' else 'string'}, "
                                  f"got {value!r}", "e.g. --set ray.storage_path=/shared/ray" if key == "storage_path"
                                  else "e.g. --set ray.address=local")
        elif key == "shards":
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"config field 'ray.shards' must be an integer >= 1, got {value!r}",
                                  "e.g. --shards 2")
        elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ConfigError(f"config field 'ray.{key}' must be a number >= 0, got {value!r}",
                              f"e.g. --set ray.{key}=1")
    if ray.get("cpus_per_trial", 1) == 0:
        raise ConfigError("config field 'ray.cpus_per_trial' must be > 0, got 0", "e.g. --set ray.cpus_per_trial=1")


def finalize(cfg: RunConfig) -> RunConfig:
    """Cross-field checks once everything is merged, then the precision that ``auto`` stands for
    on the run's device."""
    for name in ("population", "epoch_steps", "batch_size", "eval_episodes", "warmup_steps",
                 "reward_scale", "k_max"):
        if getattr(cfg, name) is None:
            raise ConfigError(f"config field {name!r} has no value", f"set {name} (the domain gives no default)")
    space = cfg.space()
    validate_search_space(space, cfg.k_max)
    fixed = _validate_fixed(cfg.fixed_hparams, space)
    if "k" in fixed and fixed["k"] > cfg.k_max:
        raise ConfigError(f"fixed_hparams.k = {fixed['k']:g} exceeds k_max {cfg.k_max}", "raise k_max")
    if cfg.k_schedule not in ("evolved", "fixed") and "k" in fixed:
        raise ConfigError(f"k_schedule {cfg.k_schedule!r} varies k, but fixed_hparams fixes k = {fixed['k']:g}",
                          "remove k from fixed_hparams or use k_schedule: fixed")
    if cfg.k_schedule not in ("evolved", "fixed") and cfg.evolve:
        raise ConfigError(f"k_schedule {cfg.k_schedule!r} is a k-SAC schedule and needs evolve: false",
                          "use --algo k-sac, or k_schedule: evolved for AAC")
    _validate_ray(cfg.ray)
    if cfg.ray.get("shards", 1) > cfg.population:
        raise ConfigError(f"ray.shards = {cfg.ray['shards']} exceeds the population ({cfg.population})",
                          "use at most one shard per member")
    min_pop = 1 if not cfg.evolve else 2
    if cfg.population < min_pop:
        raise ConfigError(f"population {cfg.population} is too small for evolution", "use population >= 2 or evolve: false")
    if cfg.total_steps < cfg.population:
        raise ConfigError(f"total_steps {cfg.total_steps} is fewer than one step per member ({cfg.population})",
                          "raise --steps")
    from .hardware import auto_precision, resolve_device
    try:
        resolve_device(cfg.device)
    except RuntimeError as exc:  # torch's word on a device string it cannot read
        raise ConfigError(f"config field 'device' is {cfg.device!r}, not a device",
                          "use auto, cpu, cuda or cuda:N") from exc
    if cfg.precision == "auto":  # the run directory records what it ran with
        cfg.precision = auto_precision(cfg.device)
    return cfg


def field_help(name: str, cls=None) -> str:
    """A config field's docstring (the text under it in the class body), for ``--help``."""
    for klass in (cls or RunConfig).__mro__:  # a field's own class first, then its bases
        if dataclasses.is_dataclass(klass) and name in _field_docs(klass):
            return _field_docs(klass)[name]
    return ""


@functools.lru_cache(maxsize=None)
def _field_docs(cls) -> dict[str, str]:
    """Every field docstring of one dataclass body, parsed once (the CLI asks at start-up)."""
    import ast
    import inspect
    body = ast.parse(inspect.getsource(cls)).body[0].body
    return {node.target.id: " ".join(str(nxt.value.value).split()) for node, nxt in zip(body, body[1:])
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)}
