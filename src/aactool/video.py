"""``aac eval RUN --video DIR``: episodes of a trained policy as MP4 files, one frame per raw
simulator step (the persistence wrapper's repeats included), from the domain env's
``render_mode='rgb_array'`` (the DMC plugin renders offscreen through MuJoCo: EGL or OSMesa)."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from .rundir import TrainedPopulation, load_population
from .errors import DomainError, UsageError


class _Frames(gym.Wrapper):
    """Hands the inner env's frame to ``sink`` after its reset and after every step."""

    def __init__(self, env: gym.Env, sink: Callable[[np.ndarray], None]):
        super().__init__(env)
        self.sink = sink

    def _frame(self) -> None:
        try:
            frame = self.env.render()
        except RuntimeError as exc:  # no GL backend: the domain's own message says what to install
            raise DomainError(f"cannot render frames: {exc}") from None
        if frame is None:
            raise DomainError("the env's render() returned no frame", "its render_mode 'rgb_array' must return one")
        self.sink(frame)

    def reset(self, **kwargs):
        out = self.env.reset(**kwargs)
        self._frame()
        return out

    def step(self, action):
        out = self.env.step(action)
        self._frame()
        return out


def _writer(path: Path, fps: int):
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary behind the MP4 writer)
    except ImportError:
        raise UsageError("--video needs imageio and imageio-ffmpeg", "python -m pip install 'aactool[video]'") from None
    return imageio.get_writer(str(path), fps=fps, codec="libx264", quality=7, macro_block_size=8)


def _render_env(pop: TrainedPopulation, put: Callable[[np.ndarray], None]):
    from .envs import PersistenceWrapper, check_spaces
    domain = pop.domain()
    try:
        inner = domain.make(**{**(pop.env_kwargs or {}), "render_mode": "rgb_array"})
    except TypeError as exc:
        raise DomainError(f"domain {pop.domain_name!r} cannot render frames ({exc})",
                          "its env needs a render_mode='rgb_array' argument (gymnasium's API)") from None
    check_spaces(inner, f"domain {pop.domain_name!r}")
    if "rgb_array" not in (inner.metadata or {}).get("render_modes", []):
        inner.close()
        raise DomainError(f"domain {pop.domain_name!r} does not render rgb_array frames",
                          "videos need an env with render_modes ['rgb_array']")
    from .anchor import from_spec
    frames = _Frames(inner, put)
    return PersistenceWrapper(frames, k_max=pop.k_max, k=1, reward_scale=pop.reward_scale,
                              interface=from_spec(domain, frames, pop.interface)), \
        int((inner.metadata or {}).get("render_fps", 30))


def record_video(out_dir: str | Path, run: str | Path | None = None, member: str | int | None = "best",
                 ensemble: bool = False, top: int | None = None, k: int | None = None, episodes: int = 1,
                 seed: int = 12345, pop: TrainedPopulation | None = None) -> dict[str, Any]:
    """Write ``episodes`` MP4s of the selected policy to ``out_dir`` (``episode-<seed>.mp4``)."""
    from .evaluation import EnvGrid, _check_int, _check_seed, group_policy, run_episodes, select
    _check_int(episodes, "--video-episodes")
    _check_int(k, "--k")
    _check_seed(seed)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--video {str(out_dir)!r} is a file", "pass a directory for the MP4 files")
    pop = pop or load_population(run)
    sel = select(pop, member, ensemble, top)
    k_eval = int(k) if k is not None else pop.own_k(sel.k_member)
    policy = group_policy(pop, [sel.members])
    sink: list = [None]  # the open episode's MP4 writer: frames go to the encoder as they come
    counts: list[int] = []

    def put(frame: np.ndarray) -> None:
        sink[0].append_data(np.asarray(frame, np.uint8))
        counts[-1] += 1
    env, fps = _render_env(pop, put)
    grid = EnvGrid(lambda: env, 1, 1)  # the evaluator's own episode loop, on the rendering env
    files, returns = [], []
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        for e in range(episodes):
            path = out_dir / f"episode-{seed + e}.mp4"
            sink[0] = _writer(path, fps)
            counts.append(0)
            stats = run_episodes(grid, policy, [k_eval], np.array([[seed + e]]), domain=pop.domain_name,
                                 k_from_action=pop.k_max if pop.learned_k else None)
            sink[0].close()
            sink[0] = None
            files.append(str(path))
            returns.append(float(stats.returns[0, 0]))
    finally:
        if sink[0] is not None:
            sink[0].close()
        grid.close()
    return {"run": str(pop.path), "policy": sel.kind, "label": sel.label, "k": k_eval, "fps": fps,
            "videos": files, "returns": returns, "frames": counts}
