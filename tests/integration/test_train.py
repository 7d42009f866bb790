"""End-to-end training with tiny settings: run directory, resume equivalence, kill during save."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import aactool
from aactool import rundir as ckpt
from aactool.api import build_config
from aactool.errors import RunDirError
from aactool.trainer import Callbacks, Trainer, write_config

TINY = {
    "domain": "gym:Pendulum-v1", "population": 3, "total_steps": 3 * 60, "epoch_steps": 20,
    "warmup_steps": 90, "hidden": 32, "eval_episodes": 1, "batch_size": 32, "k_max": 3,
    "search_space": {"c": {"max": 2}, "a": {"max": 2}}, "device": "cpu", "seed": 7,
}

VOLATILE = ("wall_time", "epoch_seconds")


def _metrics(run_dir: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run_dir / ckpt.METRICS).read_text().splitlines()]
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


def _trainer(run_dir: Path, **over) -> Trainer:
    cfg, domain = build_config([{**TINY, **over}])
    run_dir.mkdir(parents=True, exist_ok=True)
    write_config(run_dir, cfg)
    ckpt.write_run_json(run_dir, domain=cfg.domain, status="running")
    return Trainer(cfg, domain, run_dir)


def test_run_directory_has_everything(tmp_path):
    run = aactool.train({**TINY, "runs_root": str(tmp_path / "runs")})
    files = {p.name for p in run.path.iterdir()}
    assert {"config.yaml", "metrics.jsonl", "checkpoint.pt", "final.pt", "run.json"} <= files
    assert (tmp_path / "runs" / "latest").resolve() == run.path.resolve()
    m = run.metrics()
    assert [r["epoch"] for r in m] == [1, 2, 3]
    assert m[-1]["steps"] == 180 and m[-1]["raw_steps"] >= 180
    assert len(m[0]["fitness"]) == 3 and len(m[0]["hparams"]) == 3
    final = run.final()
    assert final["actor"].shape[0] == 3 and final["domain"] == "gym:Pendulum-v1"
    # the resolved config is written and round-trips
    assert run.config.population == 3 and run.config.epoch_steps == 20


def test_resume_is_bit_for_bit(tmp_path):
    full = _trainer(tmp_path / "full")
    full.run()
    staged = _trainer(tmp_path / "staged")
    staged.run(stop_after_epoch=1)
    assert len(_metrics(tmp_path / "staged")) == 1
    resumed = _trainer(tmp_path / "staged")  # a fresh process' view: new objects, same dir
    resumed.run(resume=True)
    assert _metrics(tmp_path / "staged") == _metrics(tmp_path / "full")
    a, b = full.members.learner.state_dict(), resumed.members.learner.state_dict()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert full.members.buffer.size == resumed.members.buffer.size
    assert torch.equal(full.members.buffer.obs[: full.members.buffer.size], resumed.members.buffer.obs[: resumed.members.buffer.size])


def _same_run(a: Trainer, b: Trainer, dir_a: Path, dir_b: Path) -> None:
    assert _metrics(dir_a) == _metrics(dir_b)
    sa, sb = a.members.learner.state_dict(), b.members.learner.state_dict()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
    assert a.members.buffer.size == b.members.buffer.size
    assert torch.equal(a.members.buffer.obs[: a.members.buffer.size], b.members.buffer.obs[: b.members.buffer.size])


def test_mid_epoch_checkpoint_resumes_bit_for_bit(tmp_path):
    """A crash inside an epoch loses at most the steps since the last checkpoint, and the resumed
    run (envs mid-episode, the epoch's metric sums, every RNG) equals the uninterrupted one."""
    full = _trainer(tmp_path / "full")
    full.run()

    class Crash(Exception):
        pass

    def crash_at(p):
        if p.steps == 3 * 30:  # epoch 2, its 10th training step
            raise Crash
    cut = _trainer(tmp_path / "cut", checkpoint_seconds=1e-9)  # a checkpoint at every step
    cut.cb = Callbacks(on_step=crash_at)
    with pytest.raises(Crash):
        cut.run()
    st = ckpt.load_state(tmp_path / "cut" / ckpt.CHECKPOINT, "checkpoint")
    assert (st["epoch"], st["epoch_step"], st["steps"]) == (1, 9, 3 * 29)  # the step before the crash
    assert "envs" in st
    resumed = _trainer(tmp_path / "cut", checkpoint_seconds=1e-9)
    resumed.run(resume=True)
    _same_run(full, resumed, tmp_path / "full", tmp_path / "cut")


def _elapsed_steps(env) -> int:
    while not hasattr(env, "_elapsed_steps"):
        env = env.env
    return env._elapsed_steps


def test_episodes_run_on_across_epochs(tmp_path):
    """No reset at an epoch start (Pendulum's episodes are 200 raw steps; an epoch here is at most
    20 decisions x k 3 = 60): member 0's episode outlives the first epochs."""
    t = _trainer(tmp_path / "r")
    t.run(stop_after_epoch=2)
    assert _elapsed_steps(t.members.collector.envs[0].env) > 60


def test_unpicklable_env_falls_back_with_one_warning(tmp_path):
    import sys as _sys
    _sys.path.insert(0, str(Path(__file__).parent))
    messages = []
    t = _trainer(tmp_path / "r", domain="faulty_envs:unpicklable", total_steps=3 * 40)
    t.cb = Callbacks(on_message=messages.append)
    t.run(stop_after_epoch=1)
    warned = [m for m in messages if "cannot be pickled" in m]
    assert len(warned) == 1, messages
    assert "envs" not in ckpt.load_state(tmp_path / "r" / ckpt.CHECKPOINT, "checkpoint")
    resumed = _trainer(tmp_path / "r", domain="faulty_envs:unpicklable", total_steps=3 * 40)
    resumed.run(resume=True)  # restarts the episodes, seeded, and finishes
    assert [r["epoch"] for r in _metrics(tmp_path / "r")] == [1, 2]


def test_resume_refuses_other_domain(tmp_path):
    t = _trainer(tmp_path / "r")
    t.run(stop_after_epoch=1)
    other = _trainer(tmp_path / "r", domain="gym:MountainCarContinuous-v0")
    with pytest.raises(RunDirError, match="domain"):
        other.run(resume=True)


def test_truncated_checkpoint_is_a_clear_error(tmp_path):
    t = _trainer(tmp_path / "r")
    t.run(stop_after_epoch=1)
    path = tmp_path / "r" / ckpt.CHECKPOINT
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(RunDirError, match="truncated or corrupt"):
        ckpt.load_state(path, "checkpoint")


def test_kill_during_save_leaves_loadable_checkpoint(tmp_path):
    """SIGKILL a process that saves checkpoints in a tight loop; the file always loads."""
    target = tmp_path / "ck.pt"
    code = textwrap.dedent(f"""
        import torch
        from aactool.rundir import atomic_torch_save, FORMAT_VERSION
        i = 0
        while True:
            atomic_torch_save(__import__('pathlib').Path({str(target)!r}),
                              {{"format_version": FORMAT_VERSION, "i": i, "x": torch.full((400_000,), float(i))}})
            i += 1
    """)
    import random
    rnd = random.Random(0)
    for _ in range(4):
        before = target.stat().st_mtime_ns if target.exists() else None
        proc = subprocess.Popen([sys.executable, "-c", code])
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # wait until this writer has replaced the file once
            if target.exists() and target.stat().st_mtime_ns != before:
                break
            time.sleep(0.01)
        time.sleep(rnd.uniform(0.0, 0.3))  # then kill at a random point, mid-save or not
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        st = ckpt.load_state(target, "checkpoint")
        assert torch.all(st["x"] == st["i"])
    leftovers = [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    # a killed writer may leave its temp file, but never a torn checkpoint
    assert all(p.name.startswith(".ck.pt.") for p in leftovers)


def test_existing_run_dir_is_refused(tmp_path):
    run = aactool.train({**TINY, "total_steps": 60, "run_dir": str(tmp_path / "r")})
    with pytest.raises(RunDirError, match="already holds a run"):
        aactool.train({**TINY, "total_steps": 60, "run_dir": str(run.path)})


def test_train_accepts_runconfig_without_masking_presets(tmp_path):
    from aactool.config import RunConfig
    cfg = RunConfig(domain="gym:Pendulum-v1", algo="sac", total_steps=40, epoch_steps=20, warmup_steps=20,
                    hidden=16, eval_episodes=1, batch_size=8, k_max=2, runs_root=str(tmp_path))
    run = aactool.train(cfg)
    assert run.config.population == 1 and run.config.target_tau == 0.005  # from the sac preset


@pytest.mark.parametrize("common", [True, False])
def test_fitness_uses_common_random_numbers(tmp_path, monkeypatch, common):
    """Every member is evaluated on the same episode seeds in an epoch (unless turned off)."""
    import aactool.members as members_mod  # the members' evaluation runs the episodes
    seen = []
    real = members_mod.run_episodes

    def spy(grid, policy, ks, seeds, **kw):
        seen.append(np.array(seeds))
        return real(grid, policy, ks, seeds, **kw)
    monkeypatch.setattr(members_mod, "run_episodes", spy)
    t = _trainer(tmp_path / "r", eval_episodes=3, common_eval_seeds=common)
    t.run(stop_after_epoch=2)
    assert len(seen) == 2 and seen[0].shape == (3, 3)
    for s in seen:
        assert (s == s[0]).all() == common  # one row of seeds for every member, or one each
    assert not np.array_equal(seen[0][0], seen[1][0])  # fresh episodes every epoch


def test_python_api_callback_stops_and_policy_predicts(tmp_path):
    """A callback stops the run cleanly (checkpoint at that step, status 'stopped', resumable);
    ``load_run(...).policy().predict(obs)`` gives actions in the env's units."""
    run = aactool.train({**TINY, "runs_root": str(tmp_path)},
                        callbacks=Callbacks(on_step=lambda p: p.steps >= 3 * 30))
    assert json.loads((run.path / "run.json").read_text())["status"] == "stopped"
    st = ckpt.load_state(run.path / ckpt.CHECKPOINT, "checkpoint")
    assert (st["epoch"], st["epoch_step"]) == (1, 10)
    done = aactool.resume(run.path)
    assert [r["epoch"] for r in done.metrics()] == [1, 2, 3]
    ens, one = done.policy(), done.policy(member=0)
    obs = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)  # Pendulum: cos, sin, velocity
    a, b = ens.predict(obs), one.predict(obs)
    assert a.shape == (5, 1) and a.dtype == np.float64
    assert np.all(np.abs(a) <= 2.0) and np.all(np.abs(b) <= 2.0)  # Pendulum's torque bounds
    assert not np.allclose(a, b)
    assert ens.predict(obs[0]).shape == (1,)
    assert callable(aactool.evaluate) and callable(aactool.export_policy)


def test_epochs_within_budget_by_hand():
    from aactool.schedules import epochs_within_budget
    assert epochs_within_budget(1, 100.0, 30.0, 200.0) == 4  # 100 s left = 3 more epochs of 30 s
    assert epochs_within_budget(3, 190.0, 30.0, 200.0) == 3  # the next would overrun: stop here
    assert epochs_within_budget(0, 500.0, 30.0, 200.0) == 1  # at least one epoch


def test_time_budget_fits_epochs_and_ends_inside_it(tmp_path):
    """--time-budget: the trainer measures its epochs, fits their number to the budget (one
    message), ends at an epoch boundary, and a resume keeps the fitted count."""
    messages = []
    t = _trainer(tmp_path / "r", total_steps=3 * 20 * 1000, time_budget="3s")  # steps alone: 1000 epochs
    t.cb = Callbacks(on_message=messages.append)
    t.run()
    rows = _metrics(tmp_path / "r")
    fitted = [m for m in messages if m.startswith("time budget 3s")]
    assert fitted and len(rows) < 1000 and rows[-1]["epoch"] == len(rows)
    wall = [r["wall_time"] for r in ckpt.read_metrics(tmp_path / "r")][-1]
    per_epoch = wall / len(rows)
    assert wall <= 3.0 + per_epoch  # inside the budget, give or take the first epoch's estimate
    assert json.loads((tmp_path / "r" / "run.json").read_text())["status"] == "finished"
    checkpoint, metrics = ((tmp_path / "r" / f).read_bytes() for f in (ckpt.CHECKPOINT, ckpt.METRICS))
    again = _trainer(tmp_path / "r", total_steps=3 * 20 * 1000, time_budget="3s")
    again.cb = Callbacks(on_message=messages.append)
    again.run(resume=True)  # finished within its budget: nothing trains, nothing is selected
    assert (tmp_path / "r" / ckpt.CHECKPOINT).read_bytes() == checkpoint
    assert (tmp_path / "r" / ckpt.METRICS).read_bytes() == metrics
    assert not any(m.startswith("extended") for m in messages)
    with pytest.raises(Exception):
        _trainer(tmp_path / "bad", time_budget="soon")


def test_final_pt_is_the_population_as_evaluated(tmp_path):
    """final.pt of a staged run holds the hparams and fitness that epoch's evaluation measured,
    not the population after selection (bottom members copied and perturbed)."""
    t = _trainer(tmp_path / "r")
    t.run(stop_after_epoch=1)
    rec = ckpt.read_metrics(tmp_path / "r")[0]
    assert rec["lineage"], "selection ran (someone was copied)"
    final = ckpt.load_state(tmp_path / "r" / ckpt.FINAL, "final")
    assert final["hparams"] == rec["hparams"]
    assert final["fitness"] == [f if f is not None else float("-inf") for f in rec["fitness"]]
    st = ckpt.load_state(tmp_path / "r" / ckpt.CHECKPOINT, "checkpoint")
    assert st["state"]["hparams"] != rec["hparams"]  # the checkpoint carries the evolved population on


def test_run_wall_time_is_counted_once_across_checkpoints(tmp_path):
    """The budget's clock: checkpoints store the run's elapsed time without counting it twice."""
    t = _trainer(tmp_path / "r", checkpoint_seconds=1e-9)
    t.run(stop_after_epoch=1)
    st = ckpt.load_state(tmp_path / "r" / ckpt.CHECKPOINT, "checkpoint")["state"]
    spent = st["warmup_seconds"] + st["wall_time"]
    assert spent <= st["elapsed"] <= spent + 2.0  # plus set-up and checkpoint writes, not 20x


_CLOCKS = ("wall_time", "epoch_seconds", "warmup_seconds", "elapsed")


def _assert_same(a, b, where: str) -> None:
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


def _same_checkpoint(a: Path, b: Path, also: tuple[str, ...] = ()) -> None:
    """Everything a resume reads (learner, buffer, streams, every generator, the loop's state),
    but the clocks and the pickled envs: envs unpickled by a resume pickle to other bytes (after
    a plain resume too), and their episodes show in the metrics instead; ``also``: further
    fields of the loop's state left out (a time budget's own)."""
    sa, sb = (ckpt.load_state(d / ckpt.CHECKPOINT, "checkpoint") for d in (a, b))
    for st in (sa, sb):
        st.pop("envs")
        for k in (*_CLOCKS, *also):
            st["state"].pop(k)
    _assert_same(sa, sb, "checkpoint")


class _Cut(Exception):
    pass


@pytest.mark.parametrize("how", ["finished", "legacy-checkpoint", "cut-after-selection", "cut-inside-selection"])
def test_a_finished_run_extended_by_steps_equals_the_longer_run(tmp_path, how, monkeypatch):
    """`aac train --resume RUN --steps N`: a finished 3-epoch run goes on to 5 epochs exactly as a
    5-epoch run does, its last epoch's skipped selection made on resume (also from a checkpoint
    written before the trainer recorded that; made once when the run is cut right after it, and
    made again, the same, when cut between its lineage and its checkpoint)."""
    long = aactool.train({**TINY, "total_steps": 3 * 100, "run_dir": str(tmp_path / "long")})
    short = aactool.train({**TINY, "run_dir": str(tmp_path / "short")})
    assert _metrics(short.path)[-1]["lineage"] == [] and _metrics(long.path)[2]["lineage"]
    if how == "legacy-checkpoint":  # as aactool wrote it before selection_skipped existed
        st = ckpt.load_state(short.path / ckpt.CHECKPOINT, "checkpoint")
        assert st["state"].pop("selection_skipped") is True
        ckpt.atomic_torch_save(short.path / ckpt.CHECKPOINT, st)
    messages = []
    if how == "cut-inside-selection":
        from aactool import rundir
        written = rundir.set_lineage

        def set_lineage_then_cut(*args):
            written(*args)
            raise _Cut
        monkeypatch.setattr(rundir, "set_lineage", set_lineage_then_cut)
        with pytest.raises(_Cut):
            aactool.resume(short.path, total_steps=300)
        assert _metrics(short.path)[-1]["lineage"] == _metrics(long.path)[2]["lineage"]
        monkeypatch.setattr(rundir, "set_lineage", written)
        aactool.resume(short.path, callbacks=Callbacks(on_message=messages.append))
    elif how == "cut-after-selection":
        def cut(p):
            raise _Cut
        with pytest.raises(_Cut):
            aactool.resume(short.path, callbacks=Callbacks(on_step=cut, on_message=messages.append), total_steps=300)
        assert json.loads((short.path / "run.json").read_text())["status"] != "finished"
        aactool.resume(short.path)  # config.yaml now says 300 steps: a plain resume goes on
    else:
        aactool.resume(short.path, callbacks=Callbacks(on_message=messages.append), total_steps=300)
    assert any(m.startswith("extended to 300 steps") for m in messages)
    assert _metrics(short.path) == _metrics(long.path)
    _same_checkpoint(short.path, long.path)
    assert ckpt.read_config(short.path)["total_steps"] == 300
    aactool.resume(short.path, total_steps=300)  # finished at 300: nothing more, nothing made twice
    assert _metrics(short.path) == _metrics(long.path)


def test_an_unfinished_run_resumed_to_more_steps_equals_the_longer_run(tmp_path):
    long = aactool.train({**TINY, "total_steps": 3 * 100, "run_dir": str(tmp_path / "long")})
    staged = _trainer(tmp_path / "staged")
    staged.run(stop_after_epoch=2)
    aactool.resume(tmp_path / "staged", total_steps=300)
    assert _metrics(tmp_path / "staged") == _metrics(long.path)
    _same_checkpoint(tmp_path / "staged", long.path)


def test_steps_on_resume_that_cannot_continue_the_run_are_refused(tmp_path):
    """One line, before anything in the run directory changes."""
    from aactool.config import ConfigError
    from aactool.schedules import check_extension
    run = aactool.train({**TINY, "run_dir": str(tmp_path / "r")})
    before = {p.name: p.read_bytes() for p in run.path.iterdir() if p.is_file()}
    for steps, match in ((181, "finished 3 epochs of 60 steps.*at least 183"), (90, "trained 180 steps already")):
        with pytest.raises(ConfigError, match=match):
            aactool.resume(run.path, total_steps=steps)
    assert {p.name: p.read_bytes() for p in run.path.iterdir() if p.is_file()} == before
    cfg, _ = build_config([{**TINY}])
    check_extension(build_config([{**TINY, "time_budget": "1h"}])[0], 600, 3, 0, 180, "r")  # a budget run goes on
    with pytest.raises(ConfigError, match="finished 3 epochs of 60 steps.*at least 183"):
        check_extension(build_config([{**TINY, "time_budget": "1h"}])[0], 180, 3, 0, 180, "r")
    with pytest.raises(ConfigError, match="loss-ratio"):
        check_extension(build_config([{**TINY, "critic_schedule": "loss-ratio"}])[0], 600, 3, 0, 180, "r")
    short_last = build_config([{**TINY, "total_steps": 3 * 50}])[0]  # 50 training steps: epochs of 20, 20, 10
    with pytest.raises(ConfigError, match="last epoch was short"):
        check_extension(short_last, 600, 3, 0, 150, "r")
    check_extension(short_last, 600, 2, 5, 3 * 45, "r")  # still inside that short epoch: it can go on
    with pytest.raises(ConfigError, match="done 2 epochs of 60 steps.*at least 123"):
        check_extension(cfg, 121, 2, 0, 120, "r")  # an epoch boundary, and no training step more
    check_extension(cfg, 123, 2, 0, 120, "r")  # one more (short) epoch


def test_a_ray_trial_resuming_a_run_trained_on_keeps_its_new_length(tmp_path, monkeypatch):
    """A grid's seed trained on by --resume --steps N and cut: rerunning the grid's command
    (the trial rebuilds its config from the original layers) still trains it to N, not back to
    the grid's old total. Tune itself is faked: the trial only asks it for a checkpoint and reports."""
    import types
    from aactool.ray_grid import _trial
    tune = types.SimpleNamespace(get_checkpoint=lambda: None, report=lambda *a, **k: None,
                                 Checkpoint=types.SimpleNamespace(from_directory=lambda d: None))
    monkeypatch.setitem(sys.modules, "ray", types.SimpleNamespace(tune=tune))
    monkeypatch.setitem(sys.modules, "ray.tune", tune)
    long = aactool.train({**TINY, "total_steps": 3 * 100, "run_dir": str(tmp_path / "long")})
    run = aactool.train({**TINY, "run_dir": str(tmp_path / "seed-7")})

    def cut(p):
        raise _Cut
    with pytest.raises(_Cut):
        aactool.resume(run.path, callbacks=Callbacks(on_step=cut), total_steps=300)
    _trial({"layers": [{**TINY}], "run_dir": str(run.path), "threads": 1})
    assert _metrics(run.path) == _metrics(long.path)
    assert ckpt.read_config(run.path)["total_steps"] == 300


_BUDGET = ("budget_epochs", "budget_from")


def _budget_slice(path: Path, budget: str, messages: list | None = None, first: bool = False) -> int:
    """One slice of a time-budgeted run (the first starts it); the epochs it has after."""
    cb = Callbacks(on_message=messages.append) if messages is not None else None
    if first:
        aactool.train({**TINY, "total_steps": 3 * 20 * 1000, "time_budget": budget, "run_dir": str(path)},
                      callbacks=cb)
    else:
        aactool.resume(path, time_budget=budget, callbacks=cb)
    assert json.loads((path / "run.json").read_text())["status"] == "finished"
    return len(_metrics(path))


def test_a_run_in_two_time_budget_slices_equals_one_run_of_the_same_length(tmp_path):
    """`aac train --resume RUN --time-budget D`: a finished time-budgeted run trains on for D
    from now, its first slice's skipped selection made, so the two slices are bit for bit one
    run of their total length; a plain resume of a finished slice still trains nothing."""
    messages: list[str] = []
    e1 = _budget_slice(tmp_path / "sliced", "1.5s", first=True)
    before = (tmp_path / "sliced" / ckpt.METRICS).read_bytes()
    aactool.resume(tmp_path / "sliced")  # the same budget again: spent, nothing trains
    assert (tmp_path / "sliced" / ckpt.METRICS).read_bytes() == before
    e2 = _budget_slice(tmp_path / "sliced", "1.5s", messages)
    assert e2 > e1 >= 1
    assert any(m.startswith("extended to a new time budget (1.5s)") for m in messages)
    wall = [r["wall_time"] for r in ckpt.read_metrics(tmp_path / "sliced")]
    assert wall[-1] - wall[e1 - 1] <= 1.5 + 2 * (wall[-1] / e2)  # the second slice kept to its own budget
    one = aactool.train({**TINY, "total_steps": 3 * 20 * e2, "run_dir": str(tmp_path / "one")})
    assert _metrics(tmp_path / "sliced") == _metrics(one.path)
    _same_checkpoint(tmp_path / "sliced", one.path, also=_BUDGET)
    assert ckpt.read_config(tmp_path / "sliced")["time_budget"] == "1.5s"


def test_a_time_budgeted_run_resumed_with_steps_equals_the_run_of_that_length(tmp_path):
    e1 = _budget_slice(tmp_path / "b", "1s", first=True)
    aactool.resume(tmp_path / "b", total_steps=3 * 20 * (e1 + 2))
    one = aactool.train({**TINY, "total_steps": 3 * 20 * (e1 + 2), "run_dir": str(tmp_path / "one")})
    assert _metrics(tmp_path / "b") == _metrics(one.path)
    _same_checkpoint(tmp_path / "b", one.path, also=_BUDGET)
    cfg = ckpt.read_config(tmp_path / "b")
    assert cfg["time_budget"] is None and cfg["total_steps"] == 3 * 20 * (e1 + 2)


def test_slices_refuse_bad_input_in_one_line_before_any_work(tmp_path):
    from aactool.config import ConfigError
    from aactool.errors import UsageError
    run = aactool.train({**TINY, "total_steps": 3 * 50, "run_dir": str(tmp_path / "short")})  # epochs 20, 20, 10
    before = {p.name: p.read_bytes() for p in run.path.iterdir() if p.is_file()}
    for budget, match in (("0", "not a duration"), ("soon", "not a duration"), ("1h", "last epoch was short")):
        with pytest.raises(ConfigError, match=match):
            aactool.resume(run.path, time_budget=budget)
    with pytest.raises(UsageError, match="give one of them"):
        aactool.resume(run.path, time_budget="1h", total_steps=600)
    assert {p.name: p.read_bytes() for p in run.path.iterdir() if p.is_file()} == before


def test_the_cli_resumes_with_a_time_budget_and_names_bad_budgets(tmp_path):
    import sys as _sys
    from tiny_cli import tiny_train
    both = subprocess.run(tiny_train("gym:Pendulum-v1", str(tmp_path / "r"), "--time-budget", "2s", steps=3 * 10**5),
                          capture_output=True, text=True, cwd=tmp_path)
    assert both.returncode != 0 and not (tmp_path / "r").exists()  # a budget beside --steps would ignore it
    assert "--steps 300000 and --time-budget 2s" in both.stdout + both.stderr and "Traceback" not in both.stderr
    r = subprocess.run(tiny_train("gym:Pendulum-v1", str(tmp_path / "r"), "--time-budget", "2s", steps=None),
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    n = len(_metrics(tmp_path / "r"))
    base = [_sys.executable, "-m", "aactool.cli", "train", "--resume", str(tmp_path / "r"), "--quiet"]
    r = subprocess.run([*base, "--time-budget", "2s"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert len(_metrics(tmp_path / "r")) > n
    for bad in ("0", "-5m"):
        r = subprocess.run([*base, "--time-budget", bad], capture_output=True, text=True, cwd=tmp_path)
        assert r.returncode != 0
        lines = [ln for ln in (r.stdout + r.stderr).splitlines() if ln.strip()]
        assert any("time_budget" in ln and bad in ln for ln in lines), lines
        assert "Traceback" not in r.stderr


def test_a_resume_that_extends_a_run_records_its_directory_as_training_did(tmp_path, monkeypatch):
    """The CLI resolves RUN, so an extension used to write the machine's absolute path into
    config.yaml; below the working directory it stays the relative path training recorded."""
    monkeypatch.chdir(tmp_path)
    run = aactool.train({**TINY, "run_dir": "runs/r"})
    assert ckpt.read_config(run.path)["run_dir"] == "runs/r"
    aactool.resume((tmp_path / "runs/r").resolve(), total_steps=300)
    assert ckpt.read_config(tmp_path / "runs/r")["run_dir"] == "runs/r"
