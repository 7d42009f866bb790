"""The Industrial Benchmark as a gymnasium environment.

Mirrors the options of the reference ``IBGym`` (industrial-benchmark-python 2.0) with
gymnasium's API, honest observation bounds and a documented seeding scheme.

Seeding (how ours maps onto the reference)
------------------------------------------
* ``reset(seed=s)`` (``0 <= s < 2**32``) starts the episode that reference
  ``IBGym(..., init_seed=s)`` starts with: the dynamics draw from ``RandomState(s)`` exactly as
  the reference draws from numpy's global RNG after ``np.random.seed(s)``.
* ``reset()`` without a seed continues the reference's chain: at every reset the reference
  draws the next episode's seed with ``randint(0, 100000)`` right after the initial step, and
  so do we. Episode ``n`` after ``reset(seed=s)`` therefore equals the reference's ``n``-th
  episode with ``init_seed=s``.
* ``IndustrialBenchmarkEnv(init_seed=s).reset()`` is the same as ``reset(seed=s)``.
* With no seed at all (first reset, no ``init_seed``), and for seeds ``>= 2**32``, the episode
  seed is drawn from gymnasium's ``self.np_random``.

Unlike the reference, nothing touches numpy's global RNG, a step after the episode's end
raises instead of silently resetting, and actions are always converted to float64 first.
"""
from __future__ import annotations

import math
import numbers
from typing import Any

import gymnasium as gym
import numpy as np

from .dynamics import FRAME_NAMES, MARKOV_STATE_NAMES, IBDynamics

SETPOINT_RANGE = (0.0, 100.0)
REWARD_TYPES = ("classic", "delta")
ACTION_TYPES = ("continuous", "discrete")
OBSERVATION_TYPES = ("classic", "include_past")

# the reference's 27 discrete actions: every combination of -1/0/+1 (velocity, gain, shift)
DISCRETE_ACTIONS: tuple[tuple[float, float, float], ...] = tuple(
    (float(v), float(g), float(s)) for v in (-1, 0, 1) for g in (-1, 0, 1) for s in (-1, 0, 1))

# honest bounds of one frame [p, v, g, h, f, c]: steerings are clipped to [0, 100]; fatigue is
# fb * (1 + 2 alpha) / 3 with 0 <= fb <= 300 and 0 <= alpha < 1; consumption carries unbounded
# Gaussian noise, so no finite bound is honest (the reference declares [0, 1000], but consumption
# has reached ~3,500 at setpoint 100; below zero needs a > ~1-sigma draw at the lowest costs).
FRAME_LOW = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -np.inf])
FRAME_HIGH = np.array([100.0, 100.0, 100.0, 100.0, 300.0, np.inf])


def _check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def _check_positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer >= 1, got {value!r}")
    if value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def check_setpoint(setpoint: Any) -> float:
    """Return the setpoint as a float, or raise naming the value and the valid range."""
    lo, hi = SETPOINT_RANGE
    if isinstance(setpoint, bool) or not isinstance(setpoint, numbers.Real):
        raise TypeError(f"setpoint must be a number in [{lo:g}, {hi:g}], got {setpoint!r}")
    sp = float(setpoint)
    if not (lo <= sp <= hi):  # also rejects NaN
        raise ValueError(f"setpoint must be in [{lo:g}, {hi:g}], got {setpoint!r}")
    return sp


class IndustrialBenchmarkEnv(gym.Env):
    """Industrial Benchmark (Hein et al. 2017) with the reference IBGym's options.

    Args:
        setpoint: load of the plant, in [0, 100] (the paper uses 70 and 100).
        reward_type: ``"classic"``: ``-(3 fatigue + consumption)``; ``"delta"``: the change of
            that reward since the previous step (0 for the first step's predecessor).
        action_type: ``"continuous"``: ``Box(-1, 1, (3,))`` changes of velocity, gain and shift;
            ``"discrete"``: ``Discrete(27)``, every combination of -1/0/+1 (reference order).
        observation_type: ``"classic"``: the frame ``[p, v, g, h, f, c]``;
            ``"include_past"``: the last ``n_past_timesteps`` frames, newest first (the reset
            frame repeated to fill).
        reset_after_timesteps: episode length; the last step returns ``truncated=True``.
        init_seed: seed of the first unseeded ``reset()`` (the reference's ``init_seed``).
        n_past_timesteps: frames in an ``include_past`` observation.
        render_mode: ``None`` or ``"ansi"``.

    Observations are float32; the dynamics run in float64 and ``info["markov_state"]`` holds
    the 21-variable Markov state (float64, names in :data:`MARKOV_STATE_NAMES`).
    """

    metadata = {"render_modes": ["ansi"]}

    def __init__(self, setpoint: float = 70, reward_type: str = "classic",
                 action_type: str = "continuous", observation_type: str = "classic",
                 reset_after_timesteps: int = 1000, init_seed: int | None = None,
                 n_past_timesteps: int = 30, render_mode: str | None = None):
        self.setpoint = check_setpoint(setpoint)
        self.reward_type = _check_choice("reward_type", reward_type, REWARD_TYPES)
        self.action_type = _check_choice("action_type", action_type, ACTION_TYPES)
        self.observation_type = _check_choice("observation_type", observation_type,
                                              OBSERVATION_TYPES)
        self.reset_after_timesteps = _check_positive_int("reset_after_timesteps",
                                                         reset_after_timesteps)
        self.n_past_timesteps = _check_positive_int("n_past_timesteps", n_past_timesteps)
        if init_seed is not None:
            init_seed = self._check_seed(init_seed, "init_seed")
        self.init_seed = init_seed
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'ansi', got {render_mode!r}")
        self.render_mode = render_mode

        if self.action_type == "continuous":
            self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        else:
            self.action_space = gym.spaces.Discrete(len(DISCRETE_ACTIONS))
        n_frames = self.n_past_timesteps if self.observation_type == "include_past" else 1
        self.observation_space = gym.spaces.Box(
            np.tile(FRAME_LOW, n_frames).astype(np.float32),
            np.tile(FRAME_HIGH, n_frames).astype(np.float32), dtype=np.float32)

        self._ib: IBDynamics | None = None
        self._next_seed: int | None = init_seed
        self._history = np.zeros(6 * n_frames, dtype=np.float64)
        self._reward = 0.0
        self._steps = 0
        self._ended = True
        self.last_action: Any = None

    # -- helpers ----------------------------------------------------------------------------
    @staticmethod
    def _check_seed(seed: Any, what: str = "seed") -> int:
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise ValueError(f"{what} must be a non-negative integer, got {seed!r}")
        return int(seed)

    def _observation(self) -> np.ndarray:
        return self._history.astype(np.float32)

    def _markov(self) -> np.ndarray:
        return np.array(self._ib.markov_state(), dtype=np.float64)

    def _info(self) -> dict[str, Any]:
        return {"markov_state": self._markov(), "cost": self._ib.cost}

    @property
    def markov_state(self) -> dict[str, float]:
        """The current Markov state by name (a fresh dict)."""
        if self._ib is None:
            raise RuntimeError("IndustrialBenchmarkEnv has no state yet; call reset()")
        return dict(zip(MARKOV_STATE_NAMES, self._ib.markov_state()))

    @property
    def episode_seed(self) -> int | None:
        """The seed of the next unseeded reset (the reference's ``IBGym.init_seed``)."""
        return self._next_seed

    # -- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"IndustrialBenchmarkEnv.reset takes no options, got {options!r}")
        if seed is not None:
            seed = self._check_seed(seed)
            ib_seed = seed if seed < 2 ** 32 else int(self.np_random.integers(2 ** 32))
        elif self._next_seed is not None:
            ib_seed = self._next_seed
        else:
            ib_seed = int(self.np_random.integers(2 ** 32))
        self._ib = ib = IBDynamics(self.setpoint, ib_seed)
        self._next_seed = ib.draw_next_seed()
        self._history[:] = np.tile(ib.frame(), len(self._history) // 6)
        self._reward = -ib.cost
        self._steps = 0
        self._ended = False
        self.last_action = None
        return self._observation(), self._info()

    def _deltas(self, action: Any) -> tuple[float, float, float]:
        if self.action_type == "discrete":
            if isinstance(action, (bool, np.bool_)) or not isinstance(action, numbers.Integral) \
                    or not 0 <= action < len(DISCRETE_ACTIONS):
                raise ValueError(f"discrete action must be an integer in [0, 26], got {action!r}")
            return DISCRETE_ACTIONS[int(action)]
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"action must be 3 numbers (velocity, gain, shift), got {action!r}"
                             ) from exc
        if a.size != 3:
            raise ValueError(f"action must have 3 components (velocity, gain, shift), got shape "
                             f"{a.shape}")
        dv, dg, dh = a.reshape(3).tolist()
        if not (math.isfinite(dv) and math.isfinite(dg) and math.isfinite(dh)):
            raise ValueError(f"action must be finite, got {action!r}")
        return dv, dg, dh

    def step(self, action):  # type: ignore[override]
        if self._ended:
            if self._ib is None:
                raise RuntimeError("IndustrialBenchmarkEnv.step() before reset(); call reset()")
            raise RuntimeError(f"the episode ended after {self._steps} steps "
                               f"(reset_after_timesteps={self.reset_after_timesteps}); "
                               "call reset() before step()")
        dv, dg, dh = self._deltas(action)
        ib = self._ib
        cost = ib.step(dv, dg, dh)
        self.last_action = action
        hist = self._history
        if len(hist) > 6:
            hist[6:] = hist[:-6]
        hist[:6] = (ib.p, ib.v, ib.g, ib.h, ib.f, ib.c)
        new_reward = -cost
        reward = new_reward if self.reward_type == "classic" else new_reward - self._reward
        self._reward = new_reward
        self._steps += 1
        truncated = self._steps >= self.reset_after_timesteps
        self._ended = truncated
        return self._observation(), float(reward), False, truncated, self._info()

    def render(self):
        if self.render_mode != "ansi":
            return None
        if self._ib is None:
            return "IndustrialBenchmarkEnv (not reset)"
        frame = ", ".join(f"{n}={x:.3f}" for n, x in zip(FRAME_NAMES, self._ib.frame()))
        return f"step {self._steps}: reward={self._reward:.3f} {frame} action={self.last_action}"
