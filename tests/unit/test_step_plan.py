"""The planned step: one plan per epoch's counts, counter-based draws that depend only on
(member key, step, round, element), and no host sync inside a training step."""
from __future__ import annotations

import pytest
import torch

from aactool.learner import LearnerConfig, PopulationLearner
from aactool.plan import gather_between, phase_plan
from aactool.replay import BatchSource, ReplayBuffer
from aactool.streams import CounterDraws

OBS, ACT, K = 5, 2, 3
C, A = [3, 1, 2, 3], [1, 2, 0, 2]


def filled_buffer(n=300, seed=0) -> ReplayBuffer:
    g = torch.Generator().manual_seed(seed)
    buf = ReplayBuffer(1000, OBS, ACT, K)
    buf.add(torch.randn(n, OBS, generator=g).numpy(), (torch.rand(n, ACT, generator=g) * 2 - 1).numpy(),
            torch.randn(n, K, generator=g).numpy(), torch.full((n,), 2.0).numpy(), torch.zeros(n).numpy(),
            torch.randn(n, OBS, generator=g).numpy())
    return buf


def test_phase_plan_sorts_by_count_and_gives_the_prefix_sizes():
    p = phase_plan((3, 1, 2, 3))
    assert p.order == (0, 3, 2, 1) and p.active == (4, 3, 2) and p.offsets == (0, 4, 7) and p.pairs == 9
    assert phase_plan((0, 0)).active == () and phase_plan((1, 1)).identity
    assert gather_between((0, 3, 2, 1), (0, 1, 2, 3)) == (0, 3, 2, 1)
    assert phase_plan((3, 1, 2, 3)) is p  # made once per distinct counts


def test_counter_draws_are_a_pure_function_of_member_step_and_round():
    d = CounterDraws(7, range(4))
    rounds = torch.tensor([0, 0, 1])
    full = d.normal(d.base(torch.tensor([0, 2, 2]), CounterDraws.CRITIC_NOISE, rounds), 5, (16, ACT))
    alone = d.normal(d.base(torch.tensor([2]), CounterDraws.CRITIC_NOISE, torch.tensor([1])), 5, (16, ACT))
    assert torch.equal(full[2], alone[0])  # the same member, step and round: the same numbers, whoever shares the call
    assert not torch.equal(full[1], full[2])  # another round
    assert not torch.equal(full[0], full[1])  # another member
    other_step = d.normal(d.base(torch.tensor([2]), CounterDraws.CRITIC_NOISE, torch.tensor([1])), 6, (16, ACT))
    assert not torch.equal(other_step, alone)
    # a member's key is its global id's: member 2 of a run is member 0 of the shard holding 2..3
    shard = CounterDraws(7, [2, 3])
    assert torch.equal(shard.normal(shard.base(torch.tensor([0]), CounterDraws.CRITIC_NOISE, torch.tensor([1])), 5,
                                    (16, ACT)), alone)
    idx = d.indices(d.base(torch.arange(4), CounterDraws.CRITIC_INDEX, torch.zeros(4, dtype=torch.long)), 0, 5000, 300)
    assert idx.min() >= 0 and idx.max() < 300 and len(torch.unique(idx)) == 300
    z = d.normal(d.base(torch.arange(4), CounterDraws.ACTOR_NOISE, torch.zeros(4, dtype=torch.long)), 0, (20000,))
    assert abs(float(z.mean())) < 0.02 and abs(float(z.std()) - 1) < 0.02


def _learner(precision="fp32", **kw):
    eng = PopulationLearner(4, OBS, ACT, LearnerConfig(hidden=32, precision=precision, **kw), seed=3)
    eng.set_hparams([0.9, 0.95, 0.99, 0.8], [-1.0, -2.0, -0.5, -1.5])
    return eng


def test_planned_step_matches_the_per_member_reference():
    """The planned step from a BatchSource with counter draws, replayed through the per-member
    nn.Module + torch.optim.Adam reference on the very batches and noise each member drew."""
    from test_learner_exact import OBS as R_OBS, ACT as R_ACT, K as R_K, RefMember, assert_match
    from aactool.learner import Batch
    g = torch.Generator().manual_seed(4)
    buf = ReplayBuffer(1000, R_OBS, R_ACT, R_K)
    n = 200
    buf.add(torch.randn(n, R_OBS, generator=g).numpy(), (torch.rand(n, R_ACT, generator=g) * 2 - 1).numpy(),
            torch.randn(n, R_K, generator=g).numpy(), torch.randint(1, R_K + 1, (n,), generator=g).float().numpy(),
            (torch.rand(n, generator=g) < 0.2).float().numpy(), torch.randn(n, R_OBS, generator=g).numpy())
    eng = PopulationLearner(4, R_OBS, R_ACT, LearnerConfig(hidden=32, sr_anchor="step"), seed=3)
    eng.set_hparams([0.86, 0.99, 0.63, 0.998], [-1.0, -2.0, -3.5, -0.5])
    refs = [RefMember(eng, i, sr=True) for i in range(4)]
    record = []
    critic_update, actor_update = eng.critic_update, eng.actor_update

    def rec_critic(rows, batch, eps, **kw):
        record.append(("critic", eng._order[rows], batch, eps))
        return critic_update(rows, batch, eps, **kw)

    def rec_actor(rows, obs, eps):
        record.append(("actor", eng._order[rows], obs, eps))
        return actor_update(rows, obs, eps)
    eng.critic_update, eng.actor_update = rec_critic, rec_actor
    draws = CounterDraws(5, range(4))
    for step in range(2):
        record.clear()
        eng.train_step(BatchSource(buf, 16), C, A, draws, step=step)
        for r in refs:
            r.start_step()
        for kind, members, data, eps in record:
            for pos, i in enumerate(members):
                if kind == "critic":
                    refs[i].critic_update(Batch(*(t[pos] for t in data)), eps[pos])
                else:
                    refs[i].actor_update(data[pos], eps[pos])
    assert sum(1 for k, *_ in record if k == "critic") == max(C) and sum(len(m) for _, m, *_ in record) == sum(C + A)
    assert_match(eng, refs)


@pytest.mark.parametrize("precision, kw", [("fp32", {}), ("bf16", {}), ("fp32", {"target_tau": 0.005}),
                                           ("fp32", {"sr_anchor": "none", "member_chunk": 1})])
def test_host_sync_free_train_step(monkeypatch, precision, kw):
    """After the first step built the plans, a step reads nothing back from the device: every
    way a tensor reaches the host raises."""
    buf, draws = filled_buffer(), CounterDraws(0, range(4))
    eng = _learner(precision, **kw)
    eng.train_step(BatchSource(buf, 16), C, A, draws, step=0)  # builds the plans and their draw hashes
    before = eng.actor.clone()

    def no_sync(name):
        def fail(*args, **kwargs):
            raise AssertionError(f"host sync in train_step: Tensor.{name}")
        return fail
    with monkeypatch.context() as m:
        for name in ("item", "tolist", "numpy", "cpu", "__bool__", "nonzero", "__int__", "__float__"):
            m.setattr(torch.Tensor, name, no_sync(name))
        m.setattr(torch, "nonzero", no_sync("torch.nonzero"))
        metrics = eng.train_step(BatchSource(buf, 16), C, A, draws, step=1)
    assert not torch.equal(before, eng.actor)  # it did train
    assert set(metrics) >= {"critic_loss", "actor_loss", "alpha", "entropy"}


def test_bf16_working_copies_are_compact_per_layer_and_follow_the_masters():
    """The matmuls read the bf16 working copy as one compact tensor per layer (a view of a flat
    row would be copied by every batched matmul); after updates it equals the masters in bf16,
    for a prefix of slots (views) and for gathered rows (SR-SAC's loop)."""
    from aactool.population import WorkingCopy

    L = PopulationLearner(5, 4, 2, LearnerConfig(hidden=16, precision="bf16"), seed=0)
    L._sync_working_copies()
    assert isinstance(L._critic_lp, WorkingCopy)
    for (w, b), (mw, mb) in zip(L._critic_lp.layers(slice(0, 3)), L.critic_layout.layers(L.critic[:3])):
        assert w.is_contiguous() and b.is_contiguous() and w.dtype == torch.bfloat16
        assert torch.equal(w, mw.to(torch.bfloat16)) and torch.equal(b, mb.to(torch.bfloat16))
    with torch.no_grad():
        L.critic[1:3] += 0.5
        L.critic[4] -= 0.25
    L._refresh(L.critic, L._critic_lp, slice(1, 3))
    L._refresh(L.critic, L._critic_lp, torch.tensor([4]))
    for (w, _), (mw, _) in zip(L._critic_lp.layers(slice(None)), L.critic_layout.layers(L.critic)):
        assert torch.equal(w, mw.to(torch.bfloat16))
    gathered = L._critic_lp.layers(torch.tensor([4, 0]))
    assert torch.equal(gathered[0][0], L.critic_layout.layers(L.critic[[4, 0]])[0][0].to(torch.bfloat16))
