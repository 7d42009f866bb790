"""The batched engine against a straightforward per-member nn.Module + torch.optim.Adam SAC."""
from __future__ import annotations

import copy
import math

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F

from aactool.learner import Batch, LearnerConfig, PopulationLearner

OBS, ACT, K, B, H = 5, 2, 4, 16, 32


class RefActor(nn.Module):
    def __init__(self, published: bool = False):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(OBS, H), nn.ReLU(), nn.Linear(H, H), nn.ReLU(), nn.Linear(H, 2 * ACT))
        self.published = published

    def sample(self, obs, eps):
        mu, log_std = self.net(obs).chunk(2, -1)
        if self.published:  # deep_control's nets.py: tanh, then mapped onto [low, high]
            log_std = -10.0 + 0.5 * (2.0 - -10.0) * (torch.tanh(log_std) + 1)
        else:
            log_std = log_std.clamp(-10, 2)
        std = log_std.exp()
        u = mu + std * eps
        dist = torch.distributions.Normal(mu, std)
        logp = dist.log_prob(u).sum(-1) - torch.log(1 - torch.tanh(u) ** 2 + 1e-12).sum(-1) * 0
        # exact tanh correction, stable form (identical maths to log(1 - tanh^2))
        logp = logp - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return torch.tanh(u), logp


def ref_critic():
    return nn.Sequential(nn.Linear(OBS + ACT, H), nn.ReLU(), nn.Linear(H, H), nn.ReLU(), nn.Linear(H, 1))


def load_linear_stack(seq: nn.Sequential, layers):
    """Copy engine layer views (W [in, out], b [1, out]) for one network into nn.Linear modules."""
    lin = [m for m in seq if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for m, (w, b) in zip(lin, layers):
            m.weight.copy_(w.T)
            m.bias.copy_(b.reshape(-1))


class RefMember:
    def __init__(self, engine: PopulationLearner, i: int, sr: bool, published: bool = False, penalty: float = 0.0):
        self.actor = RefActor(published)
        self.penalty = penalty
        self.published = published
        load_linear_stack(self.actor.net, [(w[i], b[i]) for w, b in engine.actor_layout.layers(engine.actor)])
        self.q = [ref_critic(), ref_critic()]
        layers = engine.critic_layout.layers(engine.critic)  # [2P, ...]
        for c in range(2):
            load_linear_stack(self.q[c], [(w[2 * i + c], b[2 * i + c]) for w, b in layers])
        self.log_alpha = torch.tensor([math.log(0.1)], requires_grad=True)
        self.aopt = torch.optim.Adam(self.actor.parameters(), lr=3e-4)
        self.copt = torch.optim.Adam([p for q in self.q for p in q.parameters()], lr=3e-4)
        self.alopt = torch.optim.Adam([self.log_alpha], lr=1e-4, betas=(0.5, 0.999))
        self.gamma = float(engine.gamma[i])
        self.H = float(engine.target_entropy[i])
        self.sr = sr
        self.anchor = None

    def start_step(self):
        if self.sr:
            self.anchor = copy.deepcopy(self.q)

    def Q(self, qs, obs, act):
        x = torch.cat([obs, act], -1)
        return [q(x).squeeze(-1) for q in qs]

    def critic_update(self, b: Batch, eps):
        with torch.no_grad():
            a2, logp2 = self.actor.sample(b.next_obs, eps)
        q_next = self.Q(self.q, b.next_obs, a2)
        with torch.no_grad():
            disc = torch.tensor([self.gamma ** j for j in range(K)])
            y = (b.reward * disc).sum(-1) + self.gamma ** b.n_steps * (1 - b.terminated) * (
                torch.min(q_next[0], q_next[1]).detach() - self.log_alpha.exp() * logp2)
        q_sa = self.Q(self.q, b.obs, b.action)
        loss = sum(F.mse_loss(q, y) for q in q_sa)
        if self.sr:
            with torch.no_grad():
                qa = self.Q(self.anchor, b.next_obs, a2)
            loss = loss + sum(F.mse_loss(qn, qan) for qn, qan in zip(q_next, qa))
        self.copt.zero_grad()
        loss.backward()
        self.copt.step()

    def actor_update(self, obs, eps):
        a, logp = self.actor.sample(obs, eps)
        q = self.Q(self.q, obs, a)
        loss = (self.log_alpha.exp().detach() * logp - torch.min(q[0], q[1])).mean()
        if self.penalty:  # correction_penalty: lambda * ||tanh(mu)||^2, batch mean
            loss = loss + self.penalty * torch.tanh(self.actor.net(obs).chunk(2, -1)[0]).pow(2).sum(-1).mean()
        self.aopt.zero_grad()
        loss.backward()
        self.aopt.step()
        if self.published:  # deep_control's aac.py: -(exp(log_alpha) * (logp + H)).mean()
            aloss = (-self.log_alpha.exp() * (logp.detach() + self.H)).mean()
        else:
            aloss = -(self.log_alpha * (logp.detach() + self.H)).mean()
        self.alopt.zero_grad()
        aloss.backward()
        self.alopt.step()


def make_sampler(P, record, gen):
    def sample(idx):
        A = P if idx is None else len(idx)
        n = torch.randint(1, K + 1, (A, B), generator=gen).float()
        rew = torch.randn(A, B, K, generator=gen)
        rew = rew * (torch.arange(K)[None, None, :] < n[..., None])  # zero past n
        b = Batch(torch.randn(A, B, OBS, generator=gen), torch.rand(A, B, ACT, generator=gen) * 2 - 1,
                  rew, n, (torch.rand(A, B, generator=gen) < 0.2).float(), torch.randn(A, B, OBS, generator=gen))
        record.append((idx, b))
        return b
    return sample


PUBLISHED = {"log_std_bound": "tanh", "alpha_grad": "alpha"}  # the published code's maths


def run_engine_and_reference(sr_anchor: str, c, a, steps=2, member_chunk=None, published=False, penalty=0.0):
    P = len(c)
    cfg = LearnerConfig(hidden=H, sr_anchor=sr_anchor, member_chunk=member_chunk, correction_penalty=penalty,
                        **(PUBLISHED if published else {}))
    eng = PopulationLearner(P, OBS, ACT, cfg, seed=3)
    gammas = [1 - math.exp(g) for g in (-2.0, -4.5, -1.0, -6.0)][:P]
    eng.set_hparams(gammas, [-ACT * h for h in (0.5, 1.0, 1.75, 0.25)][:P])
    refs = [RefMember(eng, i, sr=sr_anchor == "step", published=published, penalty=penalty) for i in range(P)]
    record, noise = [], []
    orig_noise = eng._noise

    def rec_noise(idx, Bsz, gen):
        e = orig_noise(idx, Bsz, gen)
        noise.append(e)
        return e

    eng._noise = rec_noise
    gen = torch.Generator().manual_seed(11)
    sampler = make_sampler(P, record, gen)
    for _ in range(steps):
        record.clear(), noise.clear()
        eng.train_step(sampler, c, a, generator=torch.Generator().manual_seed(5))
        for r in refs:
            r.start_step()
        n_critic_rounds = max(c)
        for j, ((idx, b), e) in enumerate(zip(record, noise)):
            rows = list(range(P)) if idx is None else idx.tolist()
            for pos, i in enumerate(rows):
                bi = Batch(*(t[pos] for t in b))
                if j < n_critic_rounds:
                    refs[i].critic_update(bi, e[pos])
                else:
                    refs[i].actor_update(bi.obs, e[pos])
    return eng, refs


def assert_match(eng, refs, tol=2e-5):
    alayers = eng.actor_layout.layers(eng.actor)
    clayers = eng.critic_layout.layers(eng.critic)
    for i, r in enumerate(refs):
        lin = [m for m in r.actor.net if isinstance(m, nn.Linear)]
        for m, (w, b) in zip(lin, alayers):
            torch.testing.assert_close(w[i], m.weight.T, atol=tol, rtol=tol)
            torch.testing.assert_close(b[i].reshape(-1), m.bias, atol=tol, rtol=tol)
        for c in range(2):
            lin = [m for m in r.q[c] if isinstance(m, nn.Linear)]
            for m, (w, b) in zip(lin, clayers):
                torch.testing.assert_close(w[2 * i + c], m.weight.T, atol=tol, rtol=tol)
        torch.testing.assert_close(eng.log_alpha[i], r.log_alpha.detach(), atol=1e-6, rtol=1e-6)


@pytest.mark.parametrize("sr_anchor, member_chunk", [("step", None), ("none", None), ("step", 1), ("step", 3)])
def test_engine_matches_per_member_reference(sr_anchor, member_chunk):
    c, a = [3, 1, 2, 3], [1, 2, 0, 2]
    eng, refs = run_engine_and_reference(sr_anchor, c, a, steps=2, member_chunk=member_chunk)
    assert_match(eng, refs)
    # and the updates did move the parameters (a test that cannot pass by doing nothing)
    fresh = PopulationLearner(4, OBS, ACT, LearnerConfig(hidden=H), seed=3)
    assert not torch.allclose(fresh.critic, eng.critic)
    assert not torch.allclose(fresh.actor[1], eng.actor[1])
    assert torch.equal(fresh.actor[2], eng.actor[2])  # a_2 = 0: actor untouched


def test_published_log_std_and_temperature_loss_match_their_reference():
    """log_std_bound=tanh and alpha_grad=alpha against a reference written as the published code
    writes them; and the tanh bound does change the training (the clamp is inactive here)."""
    c, a = [3, 1, 2, 3], [1, 2, 0, 2]
    eng, refs = run_engine_and_reference("step", c, a, steps=2, published=True)
    assert_match(eng, refs)
    paper, _ = run_engine_and_reference("step", c, a, steps=2)
    assert not torch.allclose(paper.actor[1], eng.actor[1])
    only_tanh = PopulationLearner(4, OBS, ACT, LearnerConfig(hidden=H, log_std_bound="tanh"), seed=3)
    only_tanh.set_hparams(paper.gamma, paper.target_entropy)
    only_tanh.train_step(make_sampler(4, [], torch.Generator().manual_seed(11)), c, a,
                         generator=torch.Generator().manual_seed(5))
    clamp = PopulationLearner(4, OBS, ACT, LearnerConfig(hidden=H), seed=3)
    clamp.set_hparams(paper.gamma, paper.target_entropy)
    clamp.train_step(make_sampler(4, [], torch.Generator().manual_seed(11)), c, a,
                     generator=torch.Generator().manual_seed(5))
    assert not torch.allclose(clamp.actor[1], only_tanh.actor[1])  # the bound alone changes the training


def test_alpha_grad_alpha_scales_the_temperature_gradient_by_alpha():
    """Adam hides a constant factor in its steps, so look at the gradient it was given: its first
    moment after one actor update is (1 - beta1) * grad, alpha times the paper's with alpha_grad=alpha."""
    moments = {}
    for how in ("log-alpha", "alpha"):
        eng = PopulationLearner(3, OBS, ACT, LearnerConfig(hidden=H, alpha_grad=how, init_alpha=0.25), seed=2)
        eng.train_step(make_sampler(3, [], torch.Generator().manual_seed(1)), [1, 1, 1], [1, 1, 1],
                       generator=torch.Generator().manual_seed(4))
        moments[how] = eng.alpha_opt.exp_avg.clone()
    assert moments["log-alpha"].abs().min() > 0
    torch.testing.assert_close(moments["alpha"], 0.25 * moments["log-alpha"], rtol=1e-5, atol=0)


@pytest.mark.parametrize("seeded", ["one generator", "per member"])
def test_orthogonal_init_gives_orthogonal_weights_and_zero_biases(seeded):
    gens = [torch.Generator().manual_seed(i) for i in range(3)] if seeded == "per member" else None
    eng = PopulationLearner(3, OBS, ACT, LearnerConfig(hidden=H, weight_init="orthogonal"), seed=0,
                            init_generators=gens)
    for layout, flat in ((eng.actor_layout, eng.actor), (eng.critic_layout, eng.critic)):
        for w, b in layout.layers(flat):  # W [G, in, out]: orthonormal columns (in >= out) or rows
            gram = w.transpose(1, 2) @ w if w.shape[1] >= w.shape[2] else w @ w.transpose(1, 2)
            eye = torch.eye(gram.shape[-1]).expand_as(gram)
            torch.testing.assert_close(gram, eye, atol=1e-5, rtol=0)
            assert torch.equal(b, torch.zeros_like(b))
    assert not torch.allclose(eng.actor[0], eng.actor[1])  # each network its own draw
    default = PopulationLearner(3, OBS, ACT, LearnerConfig(hidden=H), seed=0, init_generators=gens and [
        torch.Generator().manual_seed(i) for i in range(3)])
    w0 = default.actor_layout.layers(default.actor)[1][0]
    assert not torch.allclose(w0.transpose(1, 2) @ w0, torch.eye(H).expand(3, H, H), atol=1e-2)


def test_member_isolation_bit_for_bit():
    eng = PopulationLearner(4, OBS, ACT, LearnerConfig(hidden=H), seed=1)
    before = {k: v.clone() for k, v in eng.state_dict().items()}
    gen = torch.Generator().manual_seed(0)
    eng.train_step(make_sampler(4, [], gen), [2, 0, 1, 0], [1, 0, 0, 0])
    after = eng.state_dict()
    for key in before:
        if key in ("gamma", "target_entropy"):
            continue
        for j in (1, 3):  # members with zero counts
            assert torch.equal(before[key][j], after[key][j]), key
    assert not torch.equal(before["critic"][2], after["critic"][2])
    assert torch.equal(before["actor"][2], after["actor"][2])
    assert torch.equal(after["critic_opt.steps"][[0, 2]], torch.tensor([2.0, 1.0]))


def test_sr_term_nonzero_after_first_update_and_zero_without_anchor():
    gen = torch.Generator().manual_seed(0)
    eng = PopulationLearner(2, OBS, ACT, LearnerConfig(hidden=H, sr_anchor="step"), seed=1)
    eng.train_step(make_sampler(2, [], gen), [1, 1], [0, 0])
    assert torch.all(eng.last_metrics["sr_loss"] == 0)  # first update: anchor == online critics
    eng.train_step(make_sampler(2, [], gen), [2, 2], [0, 0])
    assert torch.all(eng.last_metrics["sr_loss"] > 0)  # second update of the step: drifted
    eng2 = PopulationLearner(2, OBS, ACT, LearnerConfig(hidden=H, sr_anchor="none"), seed=1)
    eng2.train_step(make_sampler(2, [], gen), [2, 2], [0, 0])
    assert "sr_loss" not in eng2.last_metrics


def test_td_target_by_hand():
    eng = PopulationLearner(2, OBS, ACT, LearnerConfig(hidden=H), seed=0)
    eng.set_hparams([0.9, 0.5], [-1.0, -1.0])
    with torch.no_grad():
        eng.log_alpha.fill_(math.log(0.2))
    reward = torch.tensor([[[1.0, 2.0, 3.0, 0.0], [5.0, 0.0, 0.0, 0.0]],
                           [[1.0, 1.0, 1.0, 1.0], [2.0, 4.0, 0.0, 0.0]]])  # [2, 2, 4]
    n = torch.tensor([[3.0, 1.0], [4.0, 2.0]])
    term = torch.tensor([[0.0, 1.0], [0.0, 0.0]])
    batch = Batch(torch.zeros(2, 2, OBS), torch.zeros(2, 2, ACT), reward, n, term, torch.zeros(2, 2, OBS))
    q_next = torch.tensor([[[10.0, 4.0], [12.0, 6.0]], [[1.0, 2.0], [0.5, 3.0]]])  # [A, 2 critics, B]
    logp = torch.tensor([[1.0, 1.0], [-1.0, 2.0]])
    y = eng.td_target(None, batch, q_next, logp)
    expected = torch.tensor([
        [1 + 0.9 * 2 + 0.81 * 3 + 0.9 ** 3 * (10 - 0.2 * 1), 5.0],  # terminated: no bootstrap
        [1 + 0.5 + 0.25 + 0.125 + 0.5 ** 4 * (0.5 + 0.2), 2 + 0.5 * 4 + 0.25 * (2 - 0.4)],
    ])
    torch.testing.assert_close(y, expected)


def test_copy_member_transfers_everything():
    eng = PopulationLearner(3, OBS, ACT, LearnerConfig(hidden=H), seed=0)
    gen = torch.Generator().manual_seed(0)
    eng.train_step(make_sampler(3, [], gen), [1, 2, 0], [1, 1, 0])
    eng.copy_member([2], [1])
    s = eng.state_dict()
    for key, v in s.items():
        if key in ("gamma", "target_entropy"):
            continue
        assert torch.equal(v[2], v[1]), key


def test_target_network_option_polyak():
    eng = PopulationLearner(2, OBS, ACT, LearnerConfig(hidden=H, target_tau=0.5, target_delay=2), seed=0)
    start = eng.target.clone()
    gen = torch.Generator().manual_seed(0)
    eng.train_step(make_sampler(2, [], gen), [1, 1], [0, 0])
    assert torch.equal(eng.target, start)  # delay 2: not yet
    critic_now = eng.critic.clone()
    eng.train_step(make_sampler(2, [], gen), [1, 1], [0, 0])
    torch.testing.assert_close(eng.target, start.lerp(eng.critic, 0.5))
    assert not torch.equal(critic_now, eng.critic)


@pytest.mark.parametrize("fused", [True, False])
def test_batched_adam_matches_torch_adam_per_row_with_per_member_lr(fused):
    from aactool.population import BatchedAdam
    torch.manual_seed(0)
    P, n = 4, 7
    param = torch.randn(P, n)
    lrs = torch.tensor([1e-3, 3e-4, 1e-3, 5e-2])
    opt = BatchedAdam(param, lrs, betas=(0.5, 0.999))
    opt.fused = opt.fused and fused
    rows = [torch.nn.Parameter(param[i].clone()) for i in range(P)]
    refs = [torch.optim.Adam([rows[i]], lr=float(lrs[i]), betas=(0.5, 0.999)) for i in range(P)]
    for t in range(5):
        idx = torch.tensor([0, 2, 3]) if t % 2 else None
        active = [0, 2, 3] if t % 2 else [0, 1, 2, 3]
        before = param[1].clone(), opt.exp_avg[1].clone(), opt.exp_avg_sq[1].clone()
        grad = torch.randn(len(active), n)
        opt.step(idx, grad)
        for j, i in enumerate(active):
            rows[i].grad = grad[j].clone()
            refs[i].step()
        if 1 not in active:  # member 1 sat this step out: bit for bit unchanged
            assert torch.equal(param[1], before[0]) and torch.equal(opt.exp_avg[1], before[1])
            assert torch.equal(opt.exp_avg_sq[1], before[2])
    for i in range(P):
        torch.testing.assert_close(param[i], rows[i].detach(), atol=1e-6, rtol=1e-6)
    assert opt.steps.tolist() == [5, 3, 5, 5]


def test_bf16_autocast_tracks_fp32_with_fp32_master_weights():
    P = 3
    out = {}
    for precision in ("fp32", "bf16"):
        eng = PopulationLearner(P, OBS, ACT, LearnerConfig(hidden=H, precision=precision), seed=4)
        gen = torch.Generator().manual_seed(9)
        eng.train_step(make_sampler(P, [], gen), [2, 2, 2], [1, 1, 1], generator=torch.Generator().manual_seed(1))
        assert eng.critic.dtype == torch.float32 and eng.critic_opt.exp_avg.dtype == torch.float32
        out[precision] = eng
    start = PopulationLearner(P, OBS, ACT, LearnerConfig(hidden=H), seed=4)
    moved32 = (out["fp32"].critic - start.critic).abs().mean()
    diff = (out["bf16"].critic - out["fp32"].critic).abs().mean()
    assert moved32 > 0 and diff < 0.2 * moved32  # same direction of travel, bf16-sized noise


def test_sr_sac_holds_the_td_target_and_reuses_one_batch():
    """GRAC's Algorithm 1 (and the published sac.py): one batch per training step, its TD target
    and a' computed once and held while the critic repeats its update; the actor uses that batch."""
    P = 3
    eng = PopulationLearner(P, OBS, ACT, LearnerConfig(hidden=H), seed=0)
    batches, targets, actor_obs = [], [], []
    sampler = make_sampler(P, batches, torch.Generator().manual_seed(0))
    orig_target, orig_actor = eng.td_target, eng.actor_update
    eng.td_target = lambda *a, **k: (targets.append(1), orig_target(*a, **k))[1]
    eng.actor_update = lambda idx, obs, eps: (actor_obs.append(obs.clone()), orig_actor(idx, obs, eps))[1]
    before = eng.critic.clone()
    m = eng.train_step_loss_ratio(sampler, beta=0.0, max_critic_updates=4, actor_counts=[2, 1, 0],
                                  generator=torch.Generator().manual_seed(1))
    assert len(batches) == 1  # one batch for the whole step
    assert len(targets) == 1  # the TD target: once, not once per repetition
    assert m["critic_updates"].tolist() == [4.0, 4.0, 4.0]
    assert not torch.equal(before, eng.critic)
    # the actor's two rounds (members sorted by a: slots hold members 0, 1) read the same batch's states
    obs = batches[0][1].obs
    assert len(actor_obs) == 2
    torch.testing.assert_close(actor_obs[0], obs[[0, 1]])
    torch.testing.assert_close(actor_obs[1], obs[[0]])


def test_an_exception_mid_step_leaves_members_in_their_own_slots():
    eng = PopulationLearner(4, OBS, ACT, LearnerConfig(hidden=H), seed=0)
    inner = make_sampler(4, [], torch.Generator().manual_seed(0))
    calls = []

    def failing(idx):
        calls.append(idx)
        if len(calls) == 2:
            raise RuntimeError("replay storage went away")
        return inner(idx)
    before_actor = eng.actor.clone()
    with pytest.raises(RuntimeError):
        eng.train_step(failing, [1, 3, 2, 3], [0, 0, 0, 0])  # sorted slots: members 1, 3, 2, 0
    assert eng._order == (0, 1, 2, 3) and eng.anchor is None
    assert torch.equal(eng.actor, before_actor)  # no actor round ran; rows are the members' own
    assert eng.critic_opt.steps.tolist() == [1.0, 1.0, 1.0, 1.0]  # the one finished round, per member


def test_correction_penalty_matches_its_reference_and_pulls_the_mean_action_to_zero():
    """correction_penalty adds lambda * ||tanh(mu)||^2 to the actor loss: the engine equals a
    per-member reference with that term, and the penalized actors' mean actions end nearer 0."""
    c, a = [1, 1, 1, 1], [3, 3, 3, 3]
    eng, refs = run_engine_and_reference("step", c, a, steps=3, penalty=5.0)
    assert_match(eng, refs)
    plain, _ = run_engine_and_reference("step", c, a, steps=3)
    obs = torch.randn(4, 64, OBS, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        pulled = eng.actor_mean(eng.actor, obs).pow(2).mean()
        free = plain.actor_mean(plain.actor, obs).pow(2).mean()
    assert pulled < free


@pytest.mark.parametrize("actor_batch", ["fresh", "shared"])
def test_actor_batch_shared_reuses_each_critic_batch(actor_batch):
    """actor_batch shared: actor update j of a step reads the very transitions of critic update
    j (Stable-Baselines3's one batch per SAC update); fresh: its own draw."""
    from aactool.replay import BatchSource, ReplayBuffer
    from aactool.streams import CounterDraws
    buf = ReplayBuffer(300, OBS, ACT, K)
    g = torch.Generator().manual_seed(0)
    buf.add(torch.randn(300, OBS, generator=g), torch.rand(300, ACT, generator=g), torch.rand(300, K, generator=g),
            torch.ones(300), torch.zeros(300), torch.randn(300, OBS, generator=g))
    seen = []

    class Spy:  # the buffer, recording which indices each round gathers
        size = buf.size

        def gather(self, idx):
            seen.append(idx.clone())
            return buf.gather(idx)

    L = PopulationLearner(3, OBS, ACT, LearnerConfig(hidden=H, actor_batch=actor_batch), seed=0)
    L.train_step(BatchSource(Spy(), B), [1, 1, 1], [1, 1, 1], CounterDraws(0, range(3)), step=7)
    critic_idx, actor_idx = seen
    assert critic_idx.shape == actor_idx.shape == (3, B)
    assert torch.equal(critic_idx, actor_idx) == (actor_batch == "shared")
