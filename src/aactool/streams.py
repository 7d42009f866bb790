"""Per-member random streams.

Member ``i`` of a run with seed ``s`` owns a torch generator (replay sampling, exploration and
SAC's reparameterization noise, network init) and a numpy generator (env reset seeds, warm-up
and fallback random actions), both derived from ``SeedSequence(s, spawn_key=(role, i))`` only.
A member's random numbers therefore do not depend on which other members share a batched call,
on the order the engine puts them in, or on which shard of a sharded run holds it: a run
split over S shards draws exactly what the single-process run draws.
"""
from __future__ import annotations

from typing import Any, Iterable, Sequence

import numpy as np
import torch

_TORCH, _NUMPY, _INIT = 1, 2, 3  # spawn-key roles (the run's own streams use SeedSequence(s).spawn)


def _seed_of(seed: int, role: int, member: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=(role, member))


def init_generators(seed: int, members: Iterable[int]) -> list[torch.Generator]:
    """Each member's generator for its network initialisation."""
    return [torch.Generator().manual_seed(int(_seed_of(seed, _INIT, i).generate_state(1, np.uint64)[0] >> 1))
            for i in members]


class MemberStreams:
    """The random streams of members ``ids`` (global member ids; rows are addressed by their
    position in ``ids``)."""

    def __init__(self, seed: int, ids: Sequence[int]):
        self.ids = [int(i) for i in ids]
        self.torch = [torch.Generator().manual_seed(int(_seed_of(seed, _TORCH, i).generate_state(1, np.uint64)[0] >> 1))
                      for i in self.ids]
        self.np = [np.random.default_rng(_seed_of(seed, _NUMPY, i)) for i in self.ids]

    def __len__(self) -> int:
        return len(self.ids)

    def _rows(self, rows) -> list[int]:
        return list(range(len(self.ids))) if rows is None else [int(r) for r in rows]

    def randn(self, rows, shape: Sequence[int]) -> torch.Tensor:
        """``[len(rows), *shape]`` standard normals, row j from member ``rows[j]``'s stream."""
        return torch.stack([torch.randn(tuple(shape), generator=self.torch[r]) for r in self._rows(rows)])

    def randint(self, high: int, rows, n: int) -> torch.Tensor:
        """``[len(rows), n]`` integers in ``[0, high)``, row j from member ``rows[j]``'s stream."""
        return torch.stack([torch.randint(0, high, (n,), generator=self.torch[r]) for r in self._rows(rows)])

    def uniform(self, rows, low: float, high: float, size: int) -> np.ndarray:
        """``[len(rows), size]`` uniforms from the members' numpy streams."""
        return np.stack([self.np[r].uniform(low, high, size=size) for r in self._rows(rows)])

    def seed(self, row: int) -> int:
        """A fresh env reset seed for member ``row``."""
        return int(self.np[row].integers(0, 2**31 - 1))

    def state_dict(self) -> dict[str, Any]:
        return {"ids": list(self.ids), "torch": [g.get_state() for g in self.torch],
                "np": [g.bit_generator.state for g in self.np]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if list(state["ids"]) != self.ids:
            raise ValueError(f"streams of members {state['ids']} cannot load into members {self.ids}")
        for g, s in zip(self.torch, state["torch"]):
            g.set_state(s)
        for g, s in zip(self.np, state["np"]):
            g.bit_generator.state = s
