"""The example plugin in examples/lot-sizing-plugin installs and registers like a real one.

A throw-away virtualenv sees the RUNNING interpreter's packages (torch, aactool, pip,
setuptools) through a ``.pth`` file that adds its site-packages, so it works the same whether
the suite runs in an activated venv or in the system interpreter (``--system-site-packages``
would expose the *base* interpreter instead, which in a venv has none of them). The plugin is
pip-installed into it offline, then ``aac domains`` and ``aac domains check lot-sizing`` run
under the venv's interpreter. Afterwards the running interpreter must still know nothing
about the plugin.
"""
from __future__ import annotations

import importlib.metadata as md
import os
import shutil
import site
import sysconfig
import subprocess
import sys
import venv
from pathlib import Path

import pytest

PLUGIN_SRC = Path(__file__).resolve().parents[2] / "examples" / "lot-sizing-plugin"
DIST = "aac-lotsizing"


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("AACTOOL_DISABLE_PLUGIN_AUTOLOAD", "PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")
           and not k.startswith("PIP_")}
    env.update(PIP_NO_INDEX="1", PIP_DISABLE_PIP_VERSION_CHECK="1", PYTHONNOUSERSITE="1",
               COLUMNS="200", NO_COLOR="1", **extra)
    return env


def _installed_globally() -> bool:
    try:
        md.distribution(DIST)
    except md.PackageNotFoundError:
        return False
    return True


def _run(cmd: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def plugin_venv(tmp_path_factory):
    if _installed_globally():
        pytest.skip(f"{DIST} is installed in the system interpreter; the venv test would prove nothing")
    tmp = tmp_path_factory.mktemp("plugin-venv")
    # build from a copy: an in-tree setuptools build writes build/ and *.egg-info next to the source
    src = tmp / "lot-sizing-plugin"
    shutil.copytree(PLUGIN_SRC, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    env_dir = tmp / "venv"
    # no pip of its own: the running interpreter's pip (visible through the .pth file) run by the
    # venv's interpreter installs into the venv's prefix - quicker than ensurepip
    venv.EnvBuilder(system_site_packages=False, with_pip=False, symlinks=True).create(env_dir)
    py = env_dir / "bin" / "python"
    env = _clean_env()
    venv_site = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], env, tmp).stdout.strip()
    # addsitedir (not a bare path line) so the running site-packages' own .pth files - editable
    # installs of aactool and the domain plugins - are processed too
    dirs = [d for d in dict.fromkeys([sysconfig.get_path("purelib"), sysconfig.get_path("platlib"),
                                      *site.getsitepackages()]) if Path(d).is_dir()]
    (Path(venv_site) / "_running_interpreter.pth").write_text(
        "import site; " + "; ".join(f"site.addsitedir({d!r})" for d in dirs) + "\n")
    prefix = _run([str(py), "-c", "import sys; print(sys.prefix)"], env, tmp).stdout.strip()
    assert Path(prefix).resolve() == env_dir.resolve(), f"venv python has prefix {prefix}"
    r = _run([str(py), "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index", str(src)],
             env, tmp)
    assert r.returncode == 0, f"pip install failed:\n{r.stdout}\n{r.stderr}"
    yield py, env, tmp
    # the install must not have leaked into the system interpreter
    assert not _installed_globally(), f"{DIST} was installed into the system site-packages"


def test_installed_into_the_venv_only(plugin_venv):
    py, env, cwd = plugin_venv
    r = _run([str(py), "-c", "import importlib.metadata as m, aac_lotsizing, sys;"
                             "print(m.version('aac-lotsizing')); print(aac_lotsizing.__file__)"], env, cwd)
    assert r.returncode == 0, r.stderr
    version, path = r.stdout.split()
    assert version == "0.1.0"
    assert Path(path).resolve().is_relative_to((cwd / "venv").resolve()), path
    assert not _installed_globally()
    # and the system interpreter cannot import it
    r = _run([sys.executable, "-c", "import aac_lotsizing"], env, cwd)
    assert r.returncode != 0 and "ModuleNotFoundError" in r.stderr


def test_aac_domains_lists_it(plugin_venv):
    py, env, cwd = plugin_venv
    r = _run([str(py), "-m", "aactool.cli", "domains"], env, cwd)
    assert r.returncode == 0, r.stderr
    row = next((line for line in r.stdout.splitlines() if " lot-sizing " in line), None)
    assert row is not None, r.stdout
    assert DIST in row and "0.1.0" in row and " ok " in row, row
    # the system interpreter does not list it
    r = _run([sys.executable, "-m", "aactool.cli", "domains"], env, cwd)
    assert r.returncode == 0 and " lot-sizing " not in r.stdout


def test_domains_check_passes(plugin_venv):
    py, env, cwd = plugin_venv
    r = _run([str(py), "-m", "aactool.cli", "domains", "check", "lot-sizing"], env, cwd)
    assert r.returncode == 0, f"{r.stdout}\n{r.stderr}"
    assert "passes all checks" in r.stdout
    assert "FAIL" not in r.stdout
    assert "1 episode end(s)" in r.stdout  # 50 steps at k=2 = 100 periods: one 52-period episode ended


ENV_SCRIPT = """
import numpy as np
from aactool.domains import resolve
from aactool.envs import make_wrapped

dom = resolve("lot-sizing")
assert dom.distribution == "aac-lotsizing" and dom.version == "0.1.0", (dom.distribution, dom.version)
env = dom.make(horizon=5)
obs, _ = env.reset(seed=3)
assert env.observation_space.contains(obs), obs
ends = []
for t in range(5):
    obs, r, term, trunc, info = env.step(np.array([7.0], np.float32))
    assert env.observation_space.contains(obs), obs
    assert isinstance(r, float) and np.isfinite(r)
    ends.append((term, trunc))
assert ends == [(False, False)] * 4 + [(False, True)], ends
a = [env.reset(seed=11)[0]] + [env.step(np.array([30.0]))[1] for _ in range(3)]
b = [env.reset(seed=11)[0]] + [env.step(np.array([30.0]))[1] for _ in range(3)]
assert all(np.array_equal(x, y) for x, y in zip(a, b)), (a, b)
try:
    dom.make(seasonality=2.0)
except Exception as exc:
    assert type(exc).__name__ == "DomainError" and "seasonality" in str(exc), exc
else:
    raise AssertionError("bad kwarg accepted")
w = make_wrapped(dom, {"horizon": 3}, k_max=4, k=4, reward_scale=dom.defaults.reward_scale)
w.reset(seed=0)
_, rewards, term, trunc, info = w.step(np.zeros(1))
assert (term, trunc, info["n_steps"], rewards.shape) == (False, True, 3, (4,)), (term, trunc, info, rewards)
# the (s,S) rule's tensor form (what an anchored run exports) is the numpy rule, on both sides of s
import torch
h, params = dom.heuristics["(s,S)"], {"s": 40.0, "S": 120.0}
states = np.stack([np.array([v, 0.3, -0.2]) for v in np.linspace(0, 200, 41)])
ref = np.array([h.policy(params, x) for x in states])
got = h.torch_policy(params, torch.as_tensor(states)).numpy()
assert np.allclose(got, ref) and ref.min() == 0 and ref.max() == 120, (got, ref)
w = make_wrapped(dom, {}, k_max=2, interface={"anchor": "(s,S)", "params": params, "scale": None,
                                              "obs_scaling": "none"})
w.reset(seed=0)
stock = float(w.raw_observation[0])
_, _, _, _, info = w.step(np.zeros(1))
assert np.allclose(info["env_action"], h.policy(params, w.interface and np.array([stock, 0, 0]))), info
print("env ok")
"""


def test_env_semantics(plugin_venv):
    py, env, cwd = plugin_venv
    r = _run([str(py), "-c", ENV_SCRIPT], env, cwd)
    assert r.returncode == 0, f"{r.stdout}\n{r.stderr}"
    assert "env ok" in r.stdout
