"""The persistence-aware interface of Appendix B.

:class:`PersistenceWrapper` turns any env with a bounded ``Box`` action space and a 1-D
``Box`` observation space into the env AAC learns on:

* the observation is ``[k_observed, *obs]`` - the persistence is an input feature;
* one step repeats the action ``k`` times and returns the *array* of raw sub-step rewards
  (length ``max(k_max, k)``, zero past the sub-steps executed) - any member can then
  discount it with its own gamma;
* ``info["n_steps"]`` is the number of sub-steps actually executed (``< k`` when the episode
  ended inside a repeat);
* the wrapped env's own time limit ends episodes (``truncated``), never ``terminated``;
* actions come in ``[-1, 1]`` and are rescaled to the env's bounds; rewards are multiplied by
  ``reward_scale`` (``info["raw_return"]`` keeps the env's own units).
"""
from __future__ import annotations

from typing import Any, SupportsFloat  # noqa: F401  (SupportsFloat: a type comment)

import gymnasium as gym
import numpy as np

from .errors import DomainError


def check_spaces(env: gym.Env, name: str = "env") -> None:
    """Reject envs the algorithm cannot handle, saying what to do instead."""
    act = env.action_space
    if not isinstance(act, gym.spaces.Box):
        raise DomainError(
            f"{name}: action space {act} is not a continuous Box",
            "AAC is for continuous control; wrap discrete actions in a Box of your own",
        )
    if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))):
        raise DomainError(
            f"{name}: action space bounds low={act.low} high={act.high} are not finite",
            "give the env finite action bounds (a squashed policy needs them)",
        )
    if np.any(act.high <= act.low):
        raise DomainError(f"{name}: action bounds low={act.low} high={act.high} are empty",
                          "every action dimension needs high > low")
    if len(act.shape) != 1:
        raise DomainError(f"{name}: action shape {act.shape} is not 1-D",
                          "flatten the action space (reshape inside the env)")
    obs = env.observation_space
    if not isinstance(obs, gym.spaces.Box):
        raise DomainError(
            f"{name}: observation space {type(obs).__name__} is not a Box",
            "wrap the env in gymnasium.wrappers.FlattenObservation",
        )
    if len(obs.shape) != 1:
        raise DomainError(
            f"{name}: observation shape {obs.shape} is not 1-D",
            "wrap the env in gymnasium.wrappers.FlattenObservation",
        )


def _check_k(k: Any, what: str = "k") -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
        if isinstance(k, (float, np.floating)) and float(k).is_integer():
            k = int(k)
        else:
            raise TypeError(f"{what} must be an integer >= 1, got {k!r}")
    if k < 1:
        raise ValueError(f"{what} must be >= 1, got {k}")
    return int(k)


class PersistenceWrapper(gym.Wrapper):
    """Action persistence with a k-aware state and reward arrays (Appendix B)."""

    def __init__(self, env: gym.Env, k_max: int, k: int = 1, reward_scale: float = 1.0,
                 rescale_actions: bool = True, interface=None, reward_normalizer=None):
        check_spaces(env)
        super().__init__(env)
        self.k_max = _check_k(k_max, "k_max")
        self._k = _check_k(k)
        self._observed_k: int | None = None
        if not np.isfinite(reward_scale) or reward_scale == 0:
            raise ValueError(f"reward_scale must be finite and non-zero, got {reward_scale!r}")
        self.reward_scale = float(reward_scale)
        # a Domain.reward_normalizer: rewards are also divided by its value at each episode's start
        self.reward_normalizer = reward_normalizer
        self._episode_scale = self.reward_scale
        self.rescale_actions = rescale_actions
        # an aactool.anchor.Interface: what the networks see and what their action does (a
        # heuristic anchor, scaled observations); None: the raw observation, actions rescaled
        self.interface = interface
        self._raw: np.ndarray | None = None  # the raw observation the next action is decided at
        inner_obs = env.observation_space
        feat_low, feat_high = (inner_obs.low, inner_obs.high) if interface is None else interface.observed_bounds
        low = np.concatenate([[1.0], np.asarray(feat_low, np.float64)]).astype(np.float32)
        high = np.concatenate([[np.inf], np.asarray(feat_high, np.float64)]).astype(np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        act = env.action_space
        self._act_low = np.asarray(act.low, np.float64)
        self._act_high = np.asarray(act.high, np.float64)
        if rescale_actions:
            self.action_space = gym.spaces.Box(-1.0, 1.0, act.shape, dtype=np.float32)

    @property
    def action_low(self) -> np.ndarray:
        """The wrapped env's own action bounds (policy actions in [-1, 1] are rescaled to them)."""
        return self._act_low.copy()

    @property
    def action_high(self) -> np.ndarray:
        return self._act_high.copy()

    @property
    def raw_observation(self) -> np.ndarray | None:
        """The wrapped env's own observation the next action is decided at (with an interface:
        the raw one, before scaling and the anchor's proposal), without k."""
        return None if self._raw is None else self._raw.copy()

    @property
    def inner_observation_space(self) -> gym.spaces.Box:
        """The wrapped env's observation space, without the leading k feature."""
        return self.env.observation_space

    # -- persistence -------------------------------------------------------------------
    @property
    def k(self) -> int:
        return self._k

    def set_k(self, k: int) -> None:
        """Change how many times the next actions are repeated (any k >= 1)."""
        self._k = _check_k(k)

    @property
    def observed_k(self) -> int:
        """The k written into the state (differs from ``k`` only in misleading-k runs)."""
        return self._k if self._observed_k is None else self._observed_k

    def set_observed_k(self, k: int | None) -> None:
        """Show ``k`` in the state while the env repeats ``self.k`` times; None undoes it."""
        self._observed_k = None if k is None else _check_k(k, "observed k")

    @property
    def reward_len(self) -> int:
        return max(self.k_max, self._k)

    # -- gymnasium API -----------------------------------------------------------------
    def _augment(self, obs: np.ndarray) -> np.ndarray:
        if self.interface is not None:
            self._raw = np.asarray(obs, dtype=np.float64).reshape(-1)
            flat = self.interface.observe(self._raw)
        else:
            flat = np.asarray(obs, dtype=np.float32).reshape(-1)
        return np.concatenate([np.array([self.observed_k], np.float32), flat])

    def env_action(self, action: np.ndarray) -> np.ndarray:
        """Map a policy action in [-1, 1] to the env's own action (rescaled to its bounds, or
        the anchored heuristic's action at the current state plus the bounded correction)."""
        a = np.asarray(action, dtype=np.float64).reshape(self._act_low.shape)
        if self.interface is not None:
            if self._raw is None:
                raise RuntimeError("PersistenceWrapper: reset() before step()")
            return self.interface.act(self._raw, a)
        if not self.rescale_actions:
            return a
        a = np.clip(a, -1.0, 1.0)
        return self._act_low + (a + 1.0) * 0.5 * (self._act_high - self._act_low)

    def __setstate__(self, state: dict[str, Any]) -> None:
        # a checkpoint pickles its envs mid-episode: one written before reward normalization
        # existed has neither attribute, and trained with rewards times reward_scale alone
        state.setdefault("reward_normalizer", None)
        state.setdefault("_episode_scale", state.get("reward_scale", 1.0))
        self.__dict__.update(state)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if self.reward_normalizer is not None:
            scale = float(self.reward_normalizer(np.asarray(obs, np.float64).reshape(-1)))
            if not (np.isfinite(scale) and scale > 0):
                raise ValueError(f"reward_normalizer gave {scale!r} at this episode's first observation; "
                                 "it must be a positive number (floor it, e.g. max(scale, 1))")
            self._episode_scale = self.reward_scale / scale
        return self._augment(obs), info

    def step(self, action):  # type: ignore[override]
        env_action = self.env_action(action)
        rewards = np.zeros(self.reward_len, dtype=np.float64)
        terminated = truncated = False
        info: dict[str, Any] = {}
        obs = None
        n = 0
        raw_return = 0.0
        for j in range(self._k):
            obs, r, terminated, truncated, info = self.env.step(env_action)
            r = float(r)  # type: SupportsFloat
            raw_return += r
            rewards[j] = r * self._episode_scale
            n = j + 1
            if terminated or truncated:
                break
        info = dict(info)
        info["env_action"] = env_action
        info["n_steps"] = n
        info["raw_return"] = raw_return
        return self._augment(obs), rewards, bool(terminated), bool(truncated), info


def domain_env(domain, env_kwargs: dict | None) -> gym.Env:
    """The domain's env (``env_kwargs`` over its defaults) with its spaces checked (closed where
    they are refused): what the wrappers below, and a run's anchoring, build on."""
    env = domain.make(**(env_kwargs or {}))
    try:
        check_spaces(env, f"domain {domain.name!r}")
    except Exception:
        env.close()
        raise
    return env


def wrap_env(domain, env_kwargs: dict | None, k_max: int, k: int = 1, reward_scale: float = 1.0,
             interface=None, reward_normalizer=None) -> PersistenceWrapper:
    """One env of a run: the domain's env inside the persistence wrapper, with the run's
    ``interface`` as it is (an :class:`aactool.anchor.Interface`, built once for all the run's
    envs: :func:`aactool.runner.anchoring`, :func:`aactool.runner.run_interface`), or None: raw
    observations, rescaled actions. ``reward_normalizer``: the domain's, for a run that
    normalizes rewards per episode."""
    return PersistenceWrapper(domain_env(domain, env_kwargs), k_max=k_max, k=k, reward_scale=reward_scale,
                              interface=interface, reward_normalizer=reward_normalizer)


def make_wrapped(domain, env_kwargs: dict | None, k_max: int, k: int = 1,
                 reward_scale: float = 1.0, interface=None) -> PersistenceWrapper:
    """Build one env: the domain's env inside the persistence wrapper. ``interface``:
    an anchor / observation-scaling spec (:meth:`aactool.anchor.Interface.spec`), or the
    RunConfig that has it, or None (:func:`aactool.anchor.from_spec` builds it on this env)."""
    env = domain_env(domain, env_kwargs)
    try:
        iface = None
        if interface:
            from .anchor import from_spec
            iface = from_spec(domain, env, interface)
    except Exception:
        env.close()
        raise
    return PersistenceWrapper(env, k_max=k_max, k=k, reward_scale=reward_scale, interface=iface)
