"""Float32 denormals are flushed on every torch thread of a CPU training process (FTZ/DAZ): in a
long run Adam's moments of dead units decay into them, and x86 arithmetic on them is ~25x slower
(docs/development/performance-log.md)."""
from __future__ import annotations

import subprocess
import sys

from tiny_cli import faulty_env, tiny_train


def _python(code: str) -> str:
    r = subprocess.run([sys.executable, "-W", "always", "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip() + "|" + r.stderr.strip()


KEPT = ("tiny = torch.ones(1 << 20, dtype=torch.int32).view(torch.float32); "
        "print(int((tiny * 1.0).view(torch.int32).count_nonzero()), flush=True)")


def test_flushed_on_every_thread_when_set_before_torchs_first_parallel_op():
    out = _python("import torch; torch.set_num_threads(2); from aactool.hardware import flush_denormals; "
                  f"print(flush_denormals()); torch.ones(512, 512) @ torch.ones(512, 512); {KEPT}")
    assert out.split("|")[0].split() == ["True", "0"], out


def test_workers_started_first_keep_denormals_and_the_trainer_warns():
    """The probe is not trivially true: with torch's worker threads already running, setting the
    mode reaches the main thread only; a CPU run then warns once."""
    out = _python("import torch; torch.set_num_threads(2); torch.ones(512, 512) @ torch.ones(512, 512); "
                  "from aactool.hardware import flush_denormals, warn_if_denormals_kept; "
                  f"print(flush_denormals()); {KEPT}; warn_if_denormals_kept(torch.device('cpu'))")
    printed, err = out.split("|", 1)
    flushed, kept = printed.split()
    assert flushed == "False" and 0 < int(kept) < 1 << 20, out
    assert "RuntimeWarning: torch's CPU worker threads started before aactool" in err


def test_aac_train_flushes_denormals_on_all_its_threads(tmp_path):
    probe = tmp_path / "probe.txt"
    env = faulty_env(AAC_TEST_DENORMAL_PROBE=str(probe))
    cmd = tiny_train("faulty_envs:denormal_probe", str(tmp_path / "r"), "--threads", "2")
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, cwd=tmp_path)  # not ./runs/latest
    assert r.returncode == 0, r.stderr
    assert probe.read_text().split() == ["0", "2"]
    assert "RuntimeWarning" not in r.stderr


def test_the_cli_flushes_before_it_parses_anything(monkeypatch):
    """`aac` sets the mode before any of its commands runs torch (the trainer's own call comes
    too late where torch ran first, e.g. in `aac eval`)."""
    import aactool.cli as cli

    calls = []
    monkeypatch.setattr(cli, "flush_denormals", lambda: calls.append("flush") or True)
    monkeypatch.setattr(cli, "app", lambda **kw: calls.append("app") or 0)
    cli.main(["domains"])
    assert calls == ["flush", "app"]


def test_library_training_gives_the_caller_its_denormals_back(tmp_path):
    """aactool.train in someone's process flushes while it trains, then leaves the calling
    thread as it found it (global processor state is not ours to keep: hypothesis, numpy's
    subnormal checks and the like rely on IEEE denormals)."""
    import aactool
    from aactool.hardware import main_thread_flushes

    assert not main_thread_flushes()
    seen = []

    class Watch(aactool.Callback):
        def on_epoch(self, record):
            seen.append(main_thread_flushes())

    aactool.train({"domain": "gym:Pendulum-v1", "population": 2, "total_steps": 40, "epoch_steps": 20,
                   "warmup_steps": 20, "hidden": 16, "batch_size": 8, "eval_episodes": 1, "k_max": 2,
                   "run_dir": str(tmp_path / "r"), "runs_root": str(tmp_path)}, callbacks=[Watch()])
    assert seen and all(seen)  # flushed while training
    assert not main_thread_flushes()  # and given back


def test_bf16_on_a_cpu_without_bf16_units_warns(monkeypatch, tmp_path):
    """bf16 matmuls are emulated on a CPU with neither AMX nor avx512_bf16 (~90x slower than fp32
    on an AMD EPYC): a run that asks for them says so; auto resolves to fp32 there and is quiet."""
    import warnings

    import pytest
    import torch

    import aactool.hardware as hw
    from aactool.api import build_config
    from aactool.errors import AacWarning
    from aactool.trainer import Trainer, write_config

    monkeypatch.setattr(hw, "cpu_flags", lambda: {"amx_bf16": False, "avx512_bf16": False})
    assert hw.auto_precision("cpu") == "fp32"
    sets = {"domain": "gym:Pendulum-v1", "population": 2, "hidden": 16, "device": "cpu", "total_steps": 40,
            "epoch_steps": 20, "warmup_steps": 20}
    for precision, warns in (("bf16", True), ("auto", False), ("fp32", False)):
        cfg, domain = build_config([{**sets, "precision": precision}])
        run_dir = tmp_path / precision
        run_dir.mkdir()
        write_config(run_dir, cfg)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            Trainer(cfg, domain, run_dir)
        said = [str(w.message) for w in caught if issubclass(w.category, AacWarning) and "bf16" in str(w.message)]
        assert bool(said) == warns, (precision, said)
    monkeypatch.setattr(hw, "cpu_flags", lambda: {"amx_bf16": False, "avx512_bf16": True})
    with warnings.catch_warnings():
        warnings.simplefilter("error", AacWarning)
        hw.warn_if_bf16_emulated(torch.device("cpu"), "bf16")  # a CPU with the units: quiet
    with pytest.warns(AacWarning, match="use --precision auto or fp32"):
        monkeypatch.setattr(hw, "cpu_flags", lambda: {"amx_bf16": False, "avx512_bf16": False})
        hw.warn_if_bf16_emulated(torch.device("cpu"), "bf16")


def test_the_cli_prints_the_librarys_warnings_as_one_line(monkeypatch, capsys):
    import warnings

    import pytest

    import aactool.cli as cli
    from aactool.errors import AacWarning

    def app(**kw):
        warnings.warn("precision bf16 here is slow", AacWarning)
        warnings.warn("someone else's", DeprecationWarning)
        return 0

    monkeypatch.setattr(cli, "app", app)
    shown = warnings.showwarning
    with pytest.warns(DeprecationWarning, match="someone else's"):  # other warnings go where they went
        cli.main(["domains"])
    err = capsys.readouterr().err
    assert "warning: precision bf16 here is slow" in err and "AacWarning" not in err
    assert warnings.showwarning is shown  # given back
