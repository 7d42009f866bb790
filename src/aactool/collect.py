"""Collection (Algorithm 1's inner loop): every member steps its own env with its own k.

:class:`Collector` owns the members' envs and their current observations, checks what the
envs return (a faulty simulator is reported with the member and the step, never stored), and
can snapshot the envs' state for a checkpoint, so episodes run on across epochs and a resumed
run continues them exactly.

Env state is a pickle of each wrapped env, wrappers included (gymnasium's TimeLimit and
OrderEnforcing keep state too), which is exact for our OR, IB and DMC envs. Unpickling runs
code, so resume only run directories you trust. An env that cannot be pickled is restarted
(seeded) on resume, with one warning line.
"""
from __future__ import annotations

import io
import pickle
from typing import Callable, Sequence

import numpy as np
import torch

from .envs import PersistenceWrapper
from .errors import EnvFault
from .evaluation import k_of_action

_KEEP = "fix the environment; the run's last checkpoint, if it wrote one, is kept"


class Collector:
    def __init__(self, make_env: Callable[[], PersistenceWrapper], members: int, domain: str, k_max: int,
                 learned_k: bool = False, first_member: int = 0):
        """``first_member``: the global id of member 0 here (a shard's), for messages."""
        self.first = first_member
        self.envs = [make_env() for _ in range(members)]
        self.members, self.domain, self.k_max, self.learned_k = members, domain, k_max, learned_k
        self.obs_dim = self.envs[0].observation_space.shape[0]
        self.act_dim = self.envs[0].action_space.shape[0] + int(learned_k)
        self.obs = np.zeros((members, self.obs_dim), dtype=np.float32)
        # learned persistence: sum of the k each member chose, and its number of decisions
        self.k_chosen = np.zeros(members)
        self.k_decisions = np.zeros(members)

    # -- persistence -------------------------------------------------------------------
    def set_k(self, ks: Sequence[int]) -> None:
        """Each member's k from now on; the current state's k feature follows at once."""
        for env, k in zip(self.envs, ks):
            env.set_k(int(k))
        self.obs[:, 0] = [env.observed_k for env in self.envs]

    def k_chosen_mean(self) -> list[float | None]:
        return [float(s / n) if n else None for s, n in zip(self.k_chosen, self.k_decisions)]

    # -- stepping ----------------------------------------------------------------------
    def reset(self, i: int, seed: int) -> None:
        try:
            obs, _ = self.envs[i].reset(seed=seed)
        except Exception as exc:
            raise EnvFault(f"domain {self.domain!r}: member {i + self.first}'s env raised on reset: "
                           f"{type(exc).__name__}: {exc}", _KEEP) from exc
        self.obs[i] = self._check_obs(obs, i, "reset")

    def _check_obs(self, obs, i: int, where: str) -> np.ndarray:
        obs = np.asarray(obs)
        if obs.shape != (self.obs_dim,):
            raise EnvFault(f"domain {self.domain!r}: member {i + self.first}'s env returned an observation of shape "
                           f"{obs.shape} at {where}, expected {(self.obs_dim - 1,)} (+1 for k)",
                           "the env must keep its observation shape")
        if not np.all(np.isfinite(obs)):
            raise EnvFault(f"domain {self.domain!r}: member {i + self.first}'s env returned a non-finite observation "
                           f"at {where}", _KEEP)
        return obs

    def _step_one(self, i: int, action: np.ndarray, where: str):
        if self.learned_k:
            k = k_of_action(action[-1], self.k_max)
            self.envs[i].set_k(k)
            self.k_chosen[i] += k
            self.k_decisions[i] += 1
            action = action[:-1]
        try:
            obs, rew, term, trunc, info = self.envs[i].step(action)
        except Exception as exc:
            raise EnvFault(f"domain {self.domain!r}: member {i + self.first}'s env raised at {where}: "
                           f"{type(exc).__name__}: {exc}", _KEEP) from exc
        obs = self._check_obs(obs, i, where)
        if not np.all(np.isfinite(rew)):
            raise EnvFault(f"domain {self.domain!r}: member {i + self.first}'s env returned a non-finite reward at {where}",
                           _KEEP)
        return obs, rew, term, trunc, info

    def step(self, actions: np.ndarray, where: str, reset_seed: Callable[[int], int],
             members: int | None = None):
        """Members ``0..members-1`` (default all) act once; member i's ended episode is reset
        with the seed ``reset_seed(i)``. Returns the transitions ``(obs, action, rewards, n_steps,
        terminated, next_obs)`` and the raw simulator steps they took."""
        M = self.members if members is None else members
        next_obs = self.obs[:M].copy()
        rewards = np.zeros((M, self.k_max))
        n = np.zeros(M)
        term = np.zeros(M)
        done = []
        for i in range(M):
            o, r, te, tr, info = self._step_one(i, actions[i], where)
            next_obs[i], rewards[i], n[i], term[i] = o, r[: self.k_max], info["n_steps"], float(te)
            if te or tr:
                done.append(i)
        transitions = (self.obs[:M].copy(), actions[:M], rewards, n, term, next_obs)
        self.obs[:M] = next_obs
        for i in done:
            self.reset(i, reset_seed(i))
        return transitions, int(n.sum())

    # -- state -------------------------------------------------------------------------
    def snapshot(self) -> torch.Tensor | None:
        """The envs' state and observations as bytes (a uint8 tensor, loadable with
        ``weights_only``); None when an env cannot be pickled."""
        try:
            return pack({"envs": list(self.envs), "obs": self.obs, "k_chosen": self.k_chosen,
                         "k_decisions": self.k_decisions})
        except Exception:
            return None

    def restore(self, blob: torch.Tensor) -> None:
        data = unpack(blob)
        for i, env in enumerate(data["envs"]):
            self.envs[i].close()
            self.envs[i] = env
        self.obs[:] = data["obs"]
        self.k_chosen[:] = data["k_chosen"]
        self.k_decisions[:] = data["k_decisions"]

    def reset_k_stats(self) -> None:
        self.k_chosen[:] = 0
        self.k_decisions[:] = 0

    def close(self) -> None:
        for env in self.envs:
            env.close()


def pack(obj) -> torch.Tensor:
    """``obj`` pickled into a uint8 tensor (what a ``weights_only`` checkpoint can hold)."""
    buf = io.BytesIO()
    pickle.dump(obj, buf, protocol=pickle.HIGHEST_PROTOCOL)
    return torch.frombuffer(bytearray(buf.getvalue()), dtype=torch.uint8)


def unpack(blob: torch.Tensor):
    """The inverse of :func:`pack` (unpickling runs code: trusted run directories only)."""
    return pickle.loads(blob.numpy().tobytes())
