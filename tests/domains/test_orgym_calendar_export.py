"""aac-orgym: a newsvendor run with ``observe_periods_left`` exports to ONNX with the periods left
as the observation's last input feature, and the exported graph is the in-process policy."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import aactool
from aactool import rundir as ckpt
from aactool.domains import resolve
from aactool.errors import DomainError
from aactool.evaluation import select
from aactool.export import build_policy, export_policy

try:
    resolve("newsvendor")
except DomainError:
    pytest.skip("aac-orgym is not installed", allow_module_level=True)

TINY = {
    "domain": "newsvendor", "env_kwargs": {"observe_periods_left": True}, "population": 2,
    "total_steps": 2 * 40, "epoch_steps": 40, "warmup_steps": 80, "hidden": 16, "eval_episodes": 1,
    "batch_size": 16, "k_max": 2, "device": "cpu", "seed": 2, "search_space": {"c": {"max": 1}, "a": {"max": 1}},
    "anchor": "base-stock", "anchor_params": {"z": 0.0}, "obs_scaling": "bounds",
}


@pytest.mark.parametrize("form", ["additive", "relative"])
def test_the_calendar_is_the_exported_policys_last_input_feature(tmp_path, form):
    """... and the ONNX holds the whole action, whichever form the correction takes."""
    ort = pytest.importorskip("onnxruntime")
    run = aactool.train({**TINY, "anchor_form": form, "run_dir": str(tmp_path / "run")}).path
    export_policy(tmp_path / "policy.onnx", run=run, member="ensemble")  # the learned policy, not the validated choice
    card = json.loads((tmp_path / "policy.json").read_text())
    assert card["env_kwargs"] == {"observe_periods_left": True}
    assert card["observation"]["dim"] == 11 and card["observation"]["high"][-1] == 40.0
    pop = ckpt.load_population(run)
    env = pop.make_env()
    obs = []
    for seed in range(6):  # raw observations with the calendar, at several periods
        env.reset(seed=seed)
        for _ in range(7 * seed):
            env.step(np.full(1, 50.0, np.float32))
        obs.append(env.raw_observation.astype(np.float32))
    obs = np.stack(obs)
    np.testing.assert_array_equal(obs[:, -1], 40 - 7 * np.arange(6))
    sess = ort.InferenceSession(str(tmp_path / "policy.onnx"))
    names = [i.name for i in sess.get_inputs()]
    assert sess.get_inputs()[0].shape[-1] == 11
    k = np.full(len(obs), float(card["k_tuned"]), np.float32)
    got = sess.run(None, dict(zip(names, (obs, k))))[0]
    policy, _ = build_policy(pop, select(pop, None, ensemble=True))
    iface = env.interface
    assert iface.form == form
    for i in range(len(obs)):
        x = np.concatenate([[k[i]], iface.observe(obs[i].astype(np.float64))]).astype(np.float32)
        with torch.no_grad():
            u = policy._mean_action(torch.as_tensor(x)[None]).double().numpy()[0]
        np.testing.assert_allclose(got[i], iface.act(obs[i].astype(np.float64), u), rtol=1e-5, atol=1e-4)
    # the calendar reaches the networks: the same state at another period gets a different correction
    moved = obs.copy()
    moved[:, -1] = 1.0
    assert not np.allclose(sess.run(None, dict(zip(names, (moved, k))))[0], got)
