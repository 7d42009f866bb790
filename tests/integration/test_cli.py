"""The `aac` command line: help, one-line errors with exit codes, `aac domains`, `domains check`.

Most checks run ``python -m aactool.cli`` in a subprocess: real exit codes, real stdout and
stderr, installed plugins visible. ``aac train`` imports torch (about a second), so error
paths it shares with ``aac domains check`` mostly go through the latter. ``--help`` pages run
in-process through :func:`aactool.cli.main`. Fake plugin distributions written to a temporary
directory on PYTHONPATH make the listing and close-match hints independent of which domain
packages this machine has.
"""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from aactool.cli import main

COMMANDS = ["train", "eval", "ensemble", "sweep-k", "domains"]

PLUGIN = '''
import gymnasium as gym
import numpy as np
from aactool.domains import Domain


class ProbeEnv(gym.Env):
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), 0.0, False, False, {}


class FlatlessEnv(ProbeEnv):
    observation_space = gym.spaces.Box(-1.0, 1.0, (2, 2), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros((2, 2), np.float32), {}


probe = Domain(name="cli-probe", description="probe domain [not markup]", make_env=ProbeEnv)
'''


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cli-plugins")
    (root / "aac_cliprobe.py").write_text(textwrap.dedent(PLUGIN))
    (root / "aac_clibroken.py").write_text("raise ImportError('needs the [/] frobnicator')\n")
    for dist, eps in (("aac-cliprobe", "cli-probe = aac_cliprobe:probe\n"),
                      ("aac-clibroken", "cli-broken = aac_clibroken:domain\n")):
        info = root / f"{dist.replace('-', '_')}-0.3.1.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.3.1\n")
        (info / "entry_points.txt").write_text(f"[aactool.domains]\n{eps}")
    return root


def aac(*args: str, pythonpath: Path | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "AACTOOL_DISABLE_PLUGIN_AUTOLOAD"}
    env.update(COLUMNS="200", NO_COLOR="1", TERM="dumb")
    if pythonpath is not None:
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(pythonpath), env.get("PYTHONPATH")) if p)
    return subprocess.run([sys.executable, "-m", "aactool.cli", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=60)


def assert_one_line_error(r: subprocess.CompletedProcess, code: int) -> str:
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return lines[0]


# ----------------------------------------------------------------------------- help
def test_top_level_help_lists_every_command():
    r = aac("--help")
    assert r.returncode == 0, r.stderr
    assert "Usage: aac" in r.stdout
    for cmd in COMMANDS:
        assert f" {cmd} " in r.stdout, cmd
    assert "--debug" in r.stdout


def _main_exit_code(argv: list[str]) -> int:
    try:
        main(argv)
    except SystemExit as exc:
        return 0 if exc.code is None else exc.code
    return 0


@pytest.mark.parametrize("argv", [[c, "--help"] for c in COMMANDS] + [["domains", "check", "--help"]])
def test_each_subcommand_help(argv, capsys):
    assert _main_exit_code(argv) == 0
    out = capsys.readouterr().out
    assert f"Usage: aac {' '.join(argv[:-1])}" in out
    assert "--help" in out


def test_bare_aac_prints_usage_without_traceback():
    r = aac()
    assert r.returncode in (0, 2)
    assert "Usage: aac" in r.stdout + r.stderr
    assert "Traceback" not in r.stdout + r.stderr


# ----------------------------------------------------------------------------- errors
def test_unknown_domain_is_one_line_exit_2_with_close_matches(plugin_path):
    line = assert_one_line_error(aac("train", "--domain", "cli-prob", pythonpath=plugin_path), 2)
    assert "unknown domain 'cli-prob'" in line
    assert "did you mean cli-probe" in line
    assert "installed domains:" in line and "cli-broken" in line


def test_unknown_domain_without_close_match(plugin_path):
    line = assert_one_line_error(aac("train", "--domain", "nope", pythonpath=plugin_path), 2)
    assert "unknown domain 'nope'" in line and "did you mean" not in line
    assert "installed domains:" in line and "cli-probe" in line


@pytest.mark.skipif(importlib.util.find_spec("aac_orgym") is None, reason="aac-orgym not installed")
def test_newsvendor_typo_suggests_newsvendor():
    line = assert_one_line_error(aac("train", "--domain", "newsvendr"), 2)
    assert "did you mean newsvendor" in line


def test_gym_id_typo_suggests_registered_id():
    line = assert_one_line_error(aac("domains", "check", "gym:Pendulum-v9"), 2)
    assert "unknown gymnasium id 'Pendulum-v9'" in line and "gym:Pendulum-v1" in line


def test_broken_plugin_selected_is_one_line_error(plugin_path):
    line = assert_one_line_error(aac("domains", "check", "cli-broken", pythonpath=plugin_path), 2)
    assert "aac-clibroken" in line and "ImportError" in line
    assert "[/]" in line  # plugin text is printed literally, not parsed as Rich markup


def test_debug_shows_the_traceback(plugin_path):
    r = aac("--debug", "train", "--domain", "nope", pythonpath=plugin_path)
    assert r.returncode == 2
    assert "Traceback (most recent call last)" in r.stderr
    assert "DomainError" in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("error: unknown domain 'nope'")


def test_unknown_option_is_a_usage_error():
    line = assert_one_line_error(aac("train", "--no-such-flag"), 2)
    assert "No such option: --no-such-flag" in line
    assert "aac train --help" in line


def test_brackets_in_user_input_are_not_markup():
    line = assert_one_line_error(aac("domains", "check", "x[/]y"), 2)
    assert "unknown domain 'x[/]y'" in line


# ----------------------------------------------------------------------------- domains
def test_domains_lists_plugins_with_distribution_and_status(plugin_path):
    r = aac("domains", pythonpath=plugin_path)
    assert r.returncode == 0, r.stderr
    rows = {line.split("│")[1].strip(): line for line in r.stdout.splitlines() if line.count("│") >= 5}
    probe, broken = rows["cli-probe"], rows["cli-broken"]
    assert "aac-cliprobe" in probe and "0.3.1" in probe and "│ ok " in probe
    assert "probe domain [not markup]" in probe
    assert "aac-clibroken" in broken and "import failed: ImportError: needs the [/] frobnicator" in broken
    assert "gym:<gymnasium-id>" in r.stdout


@pytest.mark.skipif(importlib.util.find_spec("aac_orgym") is None, reason="aac-orgym not installed")
def test_domains_lists_installed_plugins_at_80_columns():
    # no COLUMNS: piped output is 80 columns wide; names, versions and status must survive it
    r = subprocess.run([sys.executable, "-m", "aactool.cli", "domains"], capture_output=True, text=True,
                       env={k: v for k, v in os.environ.items()
                            if k not in ("AACTOOL_DISABLE_PLUGIN_AUTOLOAD", "COLUMNS")}, timeout=60)
    assert r.returncode == 0
    row = next(line for line in r.stdout.splitlines() if "newsvendor" in line)
    assert "aac-orgym" in row and "0.1.0" in row and " ok " in row  # no column squeezed away


def test_domains_check_gym_pendulum_passes():
    r = aac("domains", "check", "gym:Pendulum-v1")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout
    assert "domain 'gym:Pendulum-v1' passes all checks" in r.stdout


def test_domains_check_plugin_passes(plugin_path):
    r = aac("domains", "check", "cli-probe", pythonpath=plugin_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "passes all checks" in r.stdout


def test_domains_check_failure_exits_1(plugin_path):
    r = aac("domains", "check", "aac_cliprobe:FlatlessEnv", pythonpath=plugin_path)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "FAIL" in r.stdout and "FlattenObservation" in r.stdout
    assert "passes all checks" not in r.stdout


def test_module_callable_domain_from_the_cli(plugin_path):
    r = aac("domains", "check", "aac_cliprobe:ProbeEnv", pythonpath=plugin_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "passes all checks" in r.stdout
