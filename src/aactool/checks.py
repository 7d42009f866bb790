"""`aac domains check`: gymnasium's env checker plus the checks AAC itself needs."""
from __future__ import annotations

import re
import warnings
from typing import Any

import numpy as np

from .domains import Domain
from .envs import PersistenceWrapper, check_spaces
from .rollouts import rollouts
from .errors import AacError


def check_domain(domain: Domain, env_kwargs: dict[str, Any] | None = None, steps: int = 50) -> list[tuple[bool, str]]:
    """Returns ``[(passed, message), ...]``; never raises for a faulty env."""
    opened: list[Any] = []
    try:
        return _check(domain, env_kwargs, steps, opened)
    finally:
        for env in opened:
            try:
                env.close()
            except Exception:
                pass


def _check(domain: Domain, env_kwargs, steps: int, opened: list) -> list[tuple[bool, str]]:
    results: list[tuple[bool, str]] = []
    try:
        env = domain.make(**(env_kwargs or {}))
        opened.append(env)
    except AacError as exc:
        return [(False, f"make_env: {exc}")]
    except Exception as exc:
        return [(False, f"make_env raised {type(exc).__name__}: {exc}")]
    results.append((True, f"make_env returned {type(env.unwrapped).__name__}"))
    try:
        check_spaces(env, f"domain {domain.name!r}")
        results.append((True, f"spaces: obs {env.observation_space.shape}, action {env.action_space}"))
    except AacError as exc:
        return results + [(False, str(exc))]
    try:
        from gymnasium.utils.env_checker import check_env
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped, skip_render_check=True)
        notes = sorted({re.sub(r"\x1b\[[0-9;]*m", "", str(w.message)).splitlines()[0][:120] for w in caught})
        results.append((True, "gymnasium check_env" + (f" (warnings: {'; '.join(notes)})" if notes else "")))
    except Exception as exc:
        results.append((False, f"gymnasium check_env: {type(exc).__name__}: {exc}"))
    try:
        wrapped = PersistenceWrapper(env, k_max=3, k=2)
        obs, _ = wrapped.reset(seed=0)
        twin = PersistenceWrapper(domain.make(**(env_kwargs or {})), k_max=3, k=2)
        opened.append(twin)
        obs2, _ = twin.reset(seed=0)
        results.append((bool(np.array_equal(obs, obs2)), "reset(seed=0) is reproducible"))
        n_done = 0
        for t in range(steps):
            o, r, term, trunc, info = wrapped.step(wrapped.action_space.sample())
            if not (np.all(np.isfinite(o)) and np.all(np.isfinite(r))):
                results.append((False, f"non-finite observation or reward at step {t}"))
                break
            if r.shape != (3,) or not 1 <= info["n_steps"] <= 2:
                results.append((False, f"persistence wrapper: bad reward array {r.shape} / n_steps {info['n_steps']}"))
                break
            if term or trunc:
                n_done += 1
                wrapped.reset()
        else:
            results.append((True, f"{steps} persistence-wrapped steps at k=2: finite observations and reward arrays"
                                  + (f", {n_done} episode end(s)" if n_done else "")))
    except Exception as exc:
        results.append((False, f"rollout raised {type(exc).__name__}: {exc}"))
    for name, heuristic in domain.heuristics.items():
        results.append(_check_heuristic(domain, env_kwargs, name, heuristic, opened))
    return results


class _Malformed(Exception):
    """A heuristic's action of the wrong size (reported as it is, not as an exception it raised)."""


def _check_heuristic(domain: Domain, env_kwargs, name: str, h, opened: list) -> tuple[bool, str]:
    """The heuristic at its bounds' midpoint on the states of two seeded episodes it plays: an
    action of the env's shape, and its tensor form (what ``--anchor`` and the ONNX export run)
    giving the same actions as the numpy one."""
    import torch
    try:
        params = {k: (float(lo) + float(hi)) / 2 for k, (lo, hi) in h.bounds.items()}
        env = domain.make(**{**(env_kwargs or {}), **h.env_kwargs})  # with the env kwargs it needs
        opened.append(env)
        shape = env.action_space.shape
        states, actions = [], []

        def policy(obs):
            a = np.asarray(h.policy(dict(params), obs), dtype=np.float64)
            if a.size != int(np.prod(shape)):
                raise _Malformed(f"heuristic {name}: policy returned {a.size} values for an action of shape {shape}")
            return a
        for _, obs, a, _ in rollouts(env, policy, (0, 1)):
            states.append(np.asarray(obs, np.float64).reshape(-1))
            actions.append(a.reshape(-1))
            if len(states) >= 400:
                break
        if h.torch_policy is None:
            return True, (f"heuristic {name}: {len(states)} states played; no torch_policy, so it cannot anchor "
                          "training (--anchor)")
        with torch.no_grad():
            got = h.torch_policy(dict(params), torch.as_tensor(np.stack(states), dtype=torch.float64))
        got = np.asarray(got, dtype=np.float64).reshape(len(states), -1)
        want = np.stack(actions)
        if got.shape != want.shape:
            return False, f"heuristic {name}: torch_policy gave shape {got.shape}, the numpy policy {want.shape}"
        err = np.abs(got - want).max(initial=0.0)
        ok = bool(np.allclose(got, want, rtol=1e-6, atol=1e-6))
        return ok, (f"heuristic {name}: torch_policy " + ("equals" if ok else "differs from")
                    + f" the numpy policy on {len(states)} states (largest difference {err:.3g})")
    except _Malformed as exc:
        return False, str(exc)
    except Exception as exc:
        return False, f"heuristic {name} raised {type(exc).__name__}: {exc}"
