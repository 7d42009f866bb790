"""Export formats: ONNX (checked in a fresh venv that has only onnxruntime and numpy), torch.export
(.pt2) and TorchScript, for a fixed-k run and a learned-k run, against the in-process ensemble."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

import aactool
from aactool import rundir as ckpt
from aactool.errors import UsageError
from aactool.evaluation import k_of_action, select
from aactool.export import build_policy, export_policy, load

TINY = {
    "domain": "gym:Pendulum-v1", "population": 3, "total_steps": 3 * 40, "epoch_steps": 20,
    "warmup_steps": 60, "hidden": 24, "eval_episodes": 1, "batch_size": 32, "k_max": 4,
    "search_space": {"c": {"max": 2}, "a": {"max": 2}}, "device": "cpu", "seed": 3,
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    fixed = aactool.train({**TINY, "run_dir": str(root / "fixed")}).path
    learned = aactool.train({**TINY, "algo": "k-sac", "k_schedule": "learned", "run_dir": str(root / "learned")}).path
    return {"fixed": fixed, "learned": learned}


def _inputs(obs_dim: int, k_max: int, n: int = 64):
    rng = np.random.default_rng(0)
    return rng.normal(size=(n, obs_dim)).astype(np.float32) * 2, rng.integers(1, k_max + 1, size=n).astype(np.float32)


def _reference(run: Path, obs: np.ndarray, k: np.ndarray):
    """The in-process ensemble: mean tanh(mu) of the members; learned k by the evaluator's own
    k_of_action on the ensemble's last coordinate."""
    pop = ckpt.load_population(run)
    policy, card = build_policy(pop, select(pop, None, ensemble=True))
    with torch.no_grad():
        x = torch.cat([torch.as_tensor(k).reshape(-1, 1), torch.as_tensor(obs)], dim=1)
        a = policy._mean_action(x).double().numpy()
    low, high = np.asarray(card["action"]["low"]), np.asarray(card["action"]["high"])
    env = a[:, :card["action"]["dim"]].clip(-1, 1)
    action = low + (env + 1) / 2 * (high - low)
    k_next = np.array([k_of_action(v, pop.k_max) for v in a[:, -1]]) if pop.learned_k else None
    return action, k_next, card


@pytest.mark.parametrize("kind", ["fixed", "learned"])
@pytest.mark.parametrize("fmt,suffix", [("pt2", ".pt2"), ("torchscript", ".pt"), ("onnx", ".onnx")])
def test_exports_match_the_in_process_ensemble(runs, tmp_path, kind, fmt, suffix):
    out = tmp_path / f"policy{suffix}"
    res = export_policy(out, run=runs[kind])  # the format follows the suffix
    assert res["format"] == fmt
    module, card = load(out)
    assert card == json.loads(out.with_suffix(".json").read_text())  # the card inside = the card beside
    obs, k = _inputs(card["observation"]["dim"], card["k_max"])
    action, k_next, _ = _reference(runs[kind], obs, k)
    if fmt == "onnx":
        outs = module.run(None, {"obs": obs, "k": k})
    elif fmt == "pt2":
        outs = module(torch.as_tensor(obs), torch.as_tensor(k))
        outs = [o.numpy() for o in outs] if isinstance(outs, tuple) else [outs.numpy()]
    else:
        outs = [module(torch.as_tensor(obs), torch.as_tensor(k)).numpy(),
                module.next_k(torch.as_tensor(obs), torch.as_tensor(k)).numpy()]
    assert outs[0].dtype == np.float64 and outs[0].shape == action.shape
    np.testing.assert_allclose(outs[0], action, atol=1e-5)
    if kind == "learned":
        assert card["persistence"]["learned"] and card["action"]["dim"] == 1
        np.testing.assert_array_equal(outs[1], k_next)
        assert ((1 <= k_next) & (k_next <= card["k_max"])).all()
    elif fmt == "torchscript":
        np.testing.assert_array_equal(outs[1], k)  # a fixed-k policy repeats the k it is given


def test_format_and_suffix_must_agree(runs, tmp_path):
    with pytest.raises(UsageError, match="has the suffix of torchscript, not of --format onnx"):
        export_policy(tmp_path / "p.pt", run=runs["fixed"], format="onnx")
    with pytest.raises(UsageError, match="unknown --format 'tflite'"):
        export_policy(tmp_path / "p.bin", run=runs["fixed"], format="tflite")


def test_the_onnx_names_no_file_of_the_checkout_that_exported_it(runs, tmp_path):
    """torch's exporter records each node's Python stack (absolute paths of this machine's
    checkout); a committed policy.onnx must not carry them."""
    import onnx
    out = tmp_path / "policy.onnx"
    export_policy(out, run=runs["learned"])
    data = out.read_bytes()
    src = str(Path(aactool.__file__).resolve().parent)
    assert src.encode() not in data and b"export.py" not in data
    model = onnx.load_from_string(data)
    assert [p.key for n in model.graph.node for p in n.metadata_props if "stack_trace" in p.key] == []
    assert "model_card" in {p.key for p in model.metadata_props}


def test_cli_ensemble_defaults_to_onnx(runs, tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from aactool.cli import app
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, ["ensemble", str(runs["fixed"])])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "policy.onnx").exists() and "onnxruntime" in res.output


_ORT_SCRIPT = textwrap.dedent("""
    import importlib.util, json, sys
    import numpy as np
    import onnxruntime as ort
    assert importlib.util.find_spec("torch") is None and importlib.util.find_spec("aactool") is None
    out = {}
    for name in sys.argv[1:]:
        sess = ort.InferenceSession(name + ".onnx", providers=["CPUExecutionProvider"])
        card = json.loads(sess.get_modelmeta().custom_metadata_map["model_card"])
        inp = np.load(name + ".in.npz")
        res = sess.run(None, {"obs": inp["obs"], "k": inp["k"]})
        np.savez(name + ".out.npz", *res)
        out[name] = card["persistence"]["learned"]
    print(json.dumps(out))
""")


@pytest.mark.slow
def test_onnx_runs_in_a_venv_with_only_onnxruntime_and_numpy(runs, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", "onnxruntime", "numpy"],
                   check=True, timeout=600)
    refs = {}
    for kind, run in runs.items():
        export_policy(tmp_path / f"{kind}.onnx", run=run)
        card = json.loads((tmp_path / f"{kind}.json").read_text())
        obs, k = _inputs(card["observation"]["dim"], card["k_max"])
        np.savez(tmp_path / f"{kind}.in.npz", obs=obs, k=k)
        refs[kind] = _reference(run, obs, k)
    (tmp_path / "run.py").write_text(_ORT_SCRIPT)
    proc = subprocess.run([str(py), "run.py", "fixed", "learned"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == {"fixed": False, "learned": True}
    for kind, (action, k_next, _) in refs.items():
        got = np.load(tmp_path / f"{kind}.out.npz")
        np.testing.assert_allclose(got["arr_0"], action, atol=1e-5)
        if k_next is not None:
            np.testing.assert_array_equal(got["arr_1"], k_next)


def test_an_onnx_that_onnxruntime_cannot_run_is_refused_at_export(tmp_path):
    """A heuristic's torch form can export to ONNX with an op that onnxruntime has no kernel for
    (Erf in float64: the first fractile rule did). The export runs the bytes in onnxruntime and
    refuses them in one line; the same graph in float32 passes."""
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    import types
    import warnings

    from aactool.export import _check_runs_in_onnxruntime

    class Erf(torch.nn.Module):
        def __init__(self, dtype):
            super().__init__()
            self.dtype = dtype

        def forward(self, obs, k):
            return torch.erf(obs.to(self.dtype))

    policy = types.SimpleNamespace(obs_dim=3, k_tuned=1)
    example = (torch.zeros(2, 3), torch.ones(2))
    data = {}
    for dtype in (torch.float32, torch.float64):
        path = tmp_path / f"{dtype}.onnx"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(Erf(dtype), example, dynamo=True, input_names=["obs", "k"]).save(str(path))
        data[dtype] = path.read_bytes()
    _check_runs_in_onnxruntime(data[torch.float32], policy)
    with pytest.raises(UsageError, match="does not run in onnxruntime.*Erf"):
        _check_runs_in_onnxruntime(data[torch.float64], policy)


def test_the_card_names_its_run_without_a_machine_path(runs, tmp_path):
    """A card packaged beside its run reads the same in any clone: the run by its directory's name."""
    out = tmp_path / "policy.pt"
    export_policy(out, run=runs["fixed"])
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["source_run"] == "fixed"
    assert str(runs["fixed"].parent) not in out.with_suffix(".json").read_text()
