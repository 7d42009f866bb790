"""A small gymnasium adapter for the DeepMind Control Suite.

* observation: the suite's dict observation flattened **in the suite's own key order** (the
  order ``task.get_observation`` builds it, as dmc2gym does, not alphabetically), float32,
  1-D ``Box(-inf, inf)``; :attr:`DMCEnv.obs_layout` says which slice holds which key;
* action: ``Box`` from the suite's ``action_spec`` (float32; ``[-1, 1]`` for every suite
  task); actions are clipped to the bounds;
* episodes: the suite's own time limit (1,000 control steps for every task of the paper) ends
  an episode with ``truncated=True, terminated=False``; ``terminated=True`` only where the suite
  reports a true terminal (discount 0 on the last step - of the standard tasks only ``lqr``);
* seeding: ``reset(seed=s)`` reseeds the task's ``RandomState`` with ``s`` before the suite's
  reset, so the episode equals ``suite.load(..., task_kwargs={"random": s})``'s first episode.

dm_control is imported lazily (first env built), so loading the plugin stays cheap.
"""
from __future__ import annotations

import difflib
import logging
import os
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["DMCEnv", "make_dmc_env", "valid_tasks"]

_suite_module: Any = None

# Messages dm_control's model compiler logs for the suite's own XML files; harmless and not
# fixable by the user, but printed once per env built (a population of 20 prints 20+ lines).
_KNOWN_NOISE = ("compiler attribute 'settotalmass' is deprecated",)


class _DropKnownNoise(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        try:
            msg = record.getMessage()
        except Exception:  # a malformed record is not ours to judge
            return True
        return not any(p in msg for p in _KNOWN_NOISE)


_noise_filter = _DropKnownNoise()


def _suite(render: bool = False) -> Any:
    """Import ``dm_control.suite`` once, with rendering off unless the user chose a backend
    (or the first env built asks for frames: then headless EGL)."""
    global _suite_module
    if _suite_module is None:
        # Training needs no rendering. "disable" never touches OpenGL (no GLFW/DISPLAY warning,
        # no failure where EGL/OSMesa are missing). Set only here, not at plugin load, so that
        # merely listing domains never changes rendering for other MuJoCo users.
        os.environ.setdefault("MUJOCO_GL", "egl" if render else "disable")
        try:
            from dm_control import suite
        except ImportError as exc:
            raise ImportError(
                f"the dmc domains need dm_control ({exc}); "
                "install it with: python -m pip install 'dm-control>=1.0.20'"
            ) from exc
        logging.getLogger("absl").addFilter(_noise_filter)
        _suite_module = suite
    return _suite_module


def valid_tasks() -> tuple[tuple[str, str], ...]:
    """Every ``(domain_name, task_name)`` pair of ``dm_control.suite.ALL_TASKS``."""
    return tuple((str(d), str(t)) for d, t in _suite().ALL_TASKS)


def _check_task(domain_name: Any, task_name: Any) -> tuple[str, str]:
    tasks = valid_tasks()
    listing = ", ".join(f"{d}/{t}" for d, t in tasks)
    example = "e.g. domain_name=cheetah task_name=run"
    if domain_name is None or task_name is None:
        raise ValueError(
            f"the dmc domain needs both env kwargs domain_name and task_name ({example}); "
            f"valid domain_name/task_name pairs (dm_control.suite.ALL_TASKS): {listing}")
    if not isinstance(domain_name, str) or not isinstance(task_name, str):
        raise ValueError(f"domain_name and task_name must be strings, got {domain_name!r} and "
                         f"{task_name!r}; valid pairs: {listing}")
    if (domain_name, task_name) in tasks:
        return domain_name, task_name
    in_domain = [t for d, t in tasks if d == domain_name]
    if in_domain:
        head = (f"dm_control domain {domain_name!r} has no task {task_name!r}; "
                f"its tasks: {', '.join(in_domain)}")
    else:
        head = f"unknown dm_control suite task {domain_name}/{task_name}"
    close = difflib.get_close_matches(f"{domain_name}/{task_name}", [f"{d}/{t}" for d, t in tasks],
                                      n=3, cutoff=0.6)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    raise ValueError(f"{head}{hint}; valid domain_name/task_name pairs "
                     f"(dm_control.suite.ALL_TASKS): {listing}")


# Suite tasks whose reset needs an OpenGL context (quadruped/escape uploads its random terrain
# to one), so they cannot run with MUJOCO_GL=disable.
_NEEDS_GL = frozenset({("quadruped", "escape")})
_GL_HINT = ("set MUJOCO_GL=egl (or osmesa, or glfw with a display) in the environment before "
            "the first dmc env is built")


def _rendering_disabled() -> bool:
    try:
        from dm_control import _render
        from dm_control._render import constants
    except Exception:  # private module moved: let the suite itself fail, if it must
        return False
    return _render.BACKEND is None or _render.BACKEND in constants.NO_RENDERER


def _seed_words(seed: int) -> int | list[int]:
    """``RandomState.seed`` takes ints below 2**32; longer seeds go in as 32-bit words."""
    if seed < 2**32:
        return seed
    words = []
    while seed:
        words.append(seed & 0xFFFFFFFF)
        seed >>= 32
    return words


class DMCEnv(gym.Env):
    """One dm_control suite task as a ``gymnasium.Env`` (see the module docstring)."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"]}

    def __init__(self, domain_name: str, task_name: str, *,
                 task_kwargs: dict[str, Any] | None = None,
                 environment_kwargs: dict[str, Any] | None = None,
                 visualize_reward: bool = False, render_mode: str | None = None,
                 render_size: tuple[int, int] = (240, 320), camera_id: int = 0):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' (or None)")
        suite = _suite(render=render_mode is not None)
        self.render_mode, self.render_size, self.camera_id = render_mode, tuple(render_size), int(camera_id)
        self.domain_name, self.task_name = _check_task(domain_name, task_name)
        if (self.domain_name, self.task_name) in _NEEDS_GL and _rendering_disabled():
            raise ValueError(
                f"dm_control's {self.domain_name}/{self.task_name} needs an OpenGL context on "
                f"reset, and rendering is off (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): "
                + _GL_HINT)
        if task_kwargs is not None and not isinstance(task_kwargs, dict):
            raise ValueError(f"task_kwargs must be a dict, got {task_kwargs!r}")
        if environment_kwargs is not None and not isinstance(environment_kwargs, dict):
            raise ValueError(f"environment_kwargs must be a dict, got {environment_kwargs!r}")
        self._env = suite.load(self.domain_name, self.task_name,
                               task_kwargs=dict(task_kwargs or {}),
                               environment_kwargs=environment_kwargs,
                               visualize_reward=visualize_reward)

        obs_spec = self._env.observation_spec()
        self.obs_keys: tuple[str, ...] = tuple(obs_spec)
        layout: dict[str, slice] = {}
        start = 0
        for key, spec in obs_spec.items():
            size = int(np.prod(spec.shape, dtype=np.int64))
            layout[key] = slice(start, start + size)
            start += size
        self.obs_layout = layout
        """Which slice of the flat observation holds which suite observation key."""
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (start,), dtype=np.float32)

        act = self._env.action_spec()
        low = np.broadcast_to(np.asarray(act.minimum, np.float64), act.shape)
        high = np.broadcast_to(np.asarray(act.maximum, np.float64), act.shape)
        self.action_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32),
                                           dtype=np.float32)
        self._act_low, self._act_high = low.copy(), high.copy()
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self._env.control_timestep())}
        self._obs_buf = np.empty(start, np.float32)
        self._needs_reset = True

    # -- helpers ---------------------------------------------------------------------------
    @property
    def dm_env(self) -> Any:
        """The wrapped ``dm_control.rl.control.Environment``."""
        return self._env

    @property
    def step_limit(self) -> float:
        """Control steps per episode under the suite's time limit (1000 for the paper's tasks)."""
        return float(getattr(self._env, "_step_limit", float("inf")))

    def _flatten(self, observation: Any) -> np.ndarray:
        out = self._obs_buf
        for key, sl in self.obs_layout.items():
            out[sl] = np.asarray(observation[key]).reshape(-1)
        return out.copy()

    # -- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)  # validates the seed (non-negative int) and seeds np_random
        if seed is not None:
            self._env.task.random.seed(_seed_words(int(seed)))
        try:
            ts = self._env.reset()
        except RuntimeError as exc:
            if "OpenGL" not in str(exc):
                raise
            raise RuntimeError(f"dm_control's {self.domain_name}/{self.task_name} needs OpenGL "
                               f"on reset ({exc}): {_GL_HINT}") from exc
        self._needs_reset = False
        return self._flatten(ts.observation), {}

    def step(self, action: Any):
        if self._needs_reset:
            raise RuntimeError(f"dmc {self.domain_name}/{self.task_name}: step() called before "
                               "reset() or after the episode ended; call reset() first")
        a = np.asarray(action, dtype=np.float64)
        if a.size != self._act_low.size:
            raise ValueError(f"action of shape {a.shape} does not fit action space "
                             f"{self.action_space}")
        a = np.clip(a.reshape(self._act_low.shape), self._act_low, self._act_high)
        ts = self._env.step(a)
        reward = 0.0 if ts.reward is None else float(ts.reward)
        discount = 1.0 if ts.discount is None else float(ts.discount)
        terminated = truncated = False
        if ts.last():
            self._needs_reset = True
            if discount == 0.0:
                terminated = True
            else:
                truncated = True
        return self._flatten(ts.observation), reward, terminated, truncated, {"discount": discount}

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the camera's frame ``[H, W, 3]`` uint8 (MuJoCo's offscreen renderer)."""
        if self.render_mode is None:
            return None
        if _rendering_disabled():
            raise RuntimeError(f"dmc {self.domain_name}/{self.task_name}: rendering is off "
                               f"(MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}); " + _GL_HINT)
        h, w = self.render_size
        try:
            return self._env.physics.render(height=h, width=w, camera_id=self.camera_id)
        except Exception as exc:  # noqa: BLE001  (no GL context: EGL/OSMesa missing)
            raise RuntimeError(f"dmc {self.domain_name}/{self.task_name}: offscreen rendering failed "
                               f"with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} ({type(exc).__name__}: {exc}); "
                               "install Debian's libegl1 and libegl-mesa0 (EGL) or libosmesa6 (OSMesa), "
                               "then " + _GL_HINT) from exc

    def close(self) -> None:
        env = getattr(self, "_env", None)
        if env is not None:
            env.close()
        super().close()


def make_dmc_env(domain_name: str | None = None, task_name: str | None = None,
                 **kwargs: Any) -> DMCEnv:
    """Build any suite task: ``make_dmc_env(domain_name="cheetah", task_name="run")``.

    Other kwargs (``task_kwargs``, ``environment_kwargs``, ``visualize_reward``) go to
    ``dm_control.suite.load``. A bad task name raises a ValueError listing the valid ones.
    """
    return DMCEnv(domain_name, task_name, **kwargs)  # type: ignore[arg-type]
