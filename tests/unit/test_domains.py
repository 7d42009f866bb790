"""The domain registry: plugin discovery (guarded), gym:<id>, module:callable, and resolve()'s errors.

Fake plugins are real distributions: a ``<name>-<version>.dist-info`` with METADATA and
entry_points.txt plus a module, written into ``tmp_path`` and put on ``sys.path`` - so
``EntryPoint.dist`` is set exactly as for an installed package.
"""
from __future__ import annotations

import re
import sys
import textwrap
from importlib import metadata
from pathlib import Path

import gymnasium as gym
import pytest

from aactool import domains as D
from aactool.domains import Domain, DomainDefaults, PluginInfo, discover, resolve
from aactool.errors import DomainError

ENV_CODE = '''
import gymnasium as gym
import numpy as np

class TinyEnv(gym.Env):
    def __init__(self, size=1.0):
        if size <= 0:
            raise ValueError("size must be > 0")
        self.size = size
        self.action_space = gym.spaces.Box(-size, size, (1,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.zeros(2, np.float32), 0.0, False, False, {}
'''

GOOD_PLUGIN = ENV_CODE + '''
from aactool.domains import Domain, DomainDefaults

domain = Domain(name="@NAME@", description="a tiny test domain", make_env=TinyEnv,
                defaults=DomainDefaults(k_max=3), env_kwargs={"size": 2.0})

def factory():
    return domain

def failing_factory():
    raise RuntimeError("factory boom")

not_a_domain = 3
'''


def good_plugin(name: str) -> str:
    return GOOD_PLUGIN.replace("@NAME@", name)


@pytest.fixture
def plugin_root(tmp_path, monkeypatch):
    """A directory on sys.path for fake modules and distributions; new modules are forgotten after."""
    root = tmp_path / "site"
    root.mkdir()
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.delenv("AACTOOL_DISABLE_PLUGIN_AUTOLOAD", raising=False)
    before = set(sys.modules)
    yield root
    for name in set(sys.modules) - before:
        if getattr(sys.modules[name], "__file__", None) and str(root) in str(sys.modules[name].__file__):
            del sys.modules[name]


_counter = iter(range(10**6))


def write_module(root: Path, code: str, prefix: str = "aacfake") -> str:
    """Write a uniquely named module (so sys.modules never serves a stale one); returns its name."""
    tag = re.sub(r"\W", "_", root.parent.name)
    name = f"{prefix}_{next(_counter)}_{tag}"
    (root / f"{name}.py").write_text(textwrap.dedent(code))
    return name


def write_dist(root: Path, dist: str, version: str, entry_points: dict[str, str]) -> None:
    info = root / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    lines = "".join(f"{name} = {value}\n" for name, value in entry_points.items())
    (info / "entry_points.txt").write_text(f"[{D.ENTRY_POINT_GROUP}]\n{lines}")


def eps_in(root: Path) -> list[metadata.EntryPoint]:
    """The entry points of the fake distributions only (not the plugins installed on this machine)."""
    return [ep for d in metadata.distributions(path=[str(root)])
            for ep in d.entry_points if ep.group == D.ENTRY_POINT_GROUP]


def by_name(infos: list[PluginInfo]) -> dict[str, PluginInfo]:
    return {i.name: i for i in infos}


# ----------------------------------------------------------------------------- discovery
def test_good_plugin_loads_with_its_distribution(plugin_root):
    mod = write_module(plugin_root, good_plugin("other-name"))
    write_dist(plugin_root, "aac-good", "1.2.3", {"good": f"{mod}:domain", "good-factory": f"{mod}:factory"})
    infos = discover(eps_in(plugin_root))
    assert [i.name for i in infos] == ["good", "good-factory"]  # sorted
    for info in infos:
        assert info.status == "ok"
        assert (info.distribution, info.version) == ("aac-good", "1.2.3")
        assert info.domain is not None
        assert info.domain.name == info.name  # the entry-point name wins over Domain.name
        assert (info.domain.distribution, info.domain.version) == ("aac-good", "1.2.3")
    dom = resolve("good", infos)
    assert dom is by_name(infos)["good"].domain
    assert dom.defaults.k_max == 3
    env = dom.make()
    assert env.size == 2.0  # the domain's default env kwargs
    assert dom.make(size=0.5).size == 0.5  # user kwargs override them


def test_broken_plugins_are_reported_and_do_not_break_others(plugin_root):
    good = write_module(plugin_root, good_plugin("good"))
    raises_import = write_module(plugin_root, "raise ImportError('needs the frobnicator package')")
    raises_other = write_module(plugin_root, "1 / 0")
    write_dist(plugin_root, "aac-good", "1.0", {"good": f"{good}:domain"})
    write_dist(plugin_root, "aac-broken", "0.9", {
        "imp": f"{raises_import}:domain",
        "zero": f"{raises_other}:domain",
        "missing-module": "aac_no_such_module_xyz:domain",
        "missing-attr": f"{good}:no_such_attribute",
        "factory-fails": f"{good}:failing_factory",
    })
    infos = by_name(discover(eps_in(plugin_root)))
    assert infos["good"].status == "ok"
    imp = infos["imp"]
    assert imp.status == "import failed: ImportError: needs the frobnicator package"
    assert (imp.distribution, imp.version, imp.domain) == ("aac-broken", "0.9", None)
    assert infos["zero"].status.startswith("import failed: ZeroDivisionError")
    assert infos["missing-module"].status.startswith("import failed: ModuleNotFoundError")
    assert "aac_no_such_module_xyz" in infos["missing-module"].status
    assert infos["missing-attr"].status.startswith("import failed: AttributeError")
    assert infos["factory-fails"].status == "factory failed: RuntimeError: factory boom"
    # resolve: the good one works, a broken one is a DomainError naming distribution and cause
    plugins = list(infos.values())
    assert resolve("good", plugins).name == "good"
    with pytest.raises(DomainError, match="from aac-broken is broken: import failed: ImportError") as ei:
        resolve("imp", plugins)
    assert "aac-broken" in ei.value.hint


def test_wrong_object_type(plugin_root):
    mod = write_module(plugin_root, good_plugin("x"))
    write_dist(plugin_root, "aac-wrong", "2.0", {"wrong": f"{mod}:not_a_domain"})
    (info,) = discover(eps_in(plugin_root))
    assert info.status == "wrong object: expected aactool.domains.Domain, got int"
    assert info.domain is None
    with pytest.raises(DomainError, match="wrong object"):
        resolve("wrong", [info])


def test_duplicate_names_name_both_distributions(plugin_root):
    a = write_module(plugin_root, good_plugin("dup"))
    b = write_module(plugin_root, good_plugin("dup"))
    write_dist(plugin_root, "aac-alpha", "1.0", {"dup": f"{a}:domain", "alpha-only": f"{a}:domain"})
    write_dist(plugin_root, "aac-beta", "1.0", {"dup": f"{b}:domain"})
    infos = discover(eps_in(plugin_root))
    dups = [i for i in infos if i.name == "dup"]
    assert len(dups) == 2
    assert {i.distribution for i in dups} == {"aac-alpha", "aac-beta"}
    for i in dups:
        assert i.status == "duplicate name 'dup' registered by aac-alpha and aac-beta"
        assert i.domain is None
    assert by_name(infos)["alpha-only"].status == "ok"  # the rest of aac-alpha is fine
    with pytest.raises(DomainError, match="duplicate name 'dup' registered by aac-alpha and aac-beta"):
        resolve("dup", infos)


def test_hand_made_entry_points_without_a_distribution(plugin_root):
    mod = write_module(plugin_root, good_plugin("solo"))
    ep = metadata.EntryPoint(name="solo", value=f"{mod}:domain", group=D.ENTRY_POINT_GROUP)
    assert ep.dist is None
    (info,) = discover([ep])
    assert (info.status, info.distribution, info.version) == ("ok", "?", "?")
    bad = metadata.EntryPoint(name="bad", value="aac_no_such_module_xyz:domain", group=D.ENTRY_POINT_GROUP)
    (info,) = discover([bad])
    assert info.status.startswith("import failed: ModuleNotFoundError")


def test_autoload_uses_installed_entry_points_and_can_be_disabled(plugin_root, monkeypatch):
    mod = write_module(plugin_root, good_plugin("x"))
    write_dist(plugin_root, "aac-autoload-probe", "0.1", {"autoload-probe": f"{mod}:domain"})
    names = {ep.name for ep in D._entry_points()}
    assert "autoload-probe" in names
    info = by_name(discover())["autoload-probe"]
    assert (info.status, info.distribution) == ("ok", "aac-autoload-probe")
    assert resolve("autoload-probe").name == "autoload-probe"

    monkeypatch.setenv("AACTOOL_DISABLE_PLUGIN_AUTOLOAD", "1")
    assert list(D._entry_points()) == []
    assert discover() == []
    with pytest.raises(DomainError) as ei:
        resolve("autoload-probe")
    assert "no domain plugins are installed" in ei.value.hint
    # an explicit list is still honoured
    assert by_name(discover(eps_in(plugin_root)))["autoload-probe"].status == "ok"


# ----------------------------------------------------------------------------- resolve errors
def _fake_info(name: str, dist: str = "aac-test") -> PluginInfo:
    dom = Domain(name=name, description="", make_env=lambda: None)
    return PluginInfo(name, dist, "1.0", "ok", dom)


def test_unknown_name_suggests_close_matches_and_lists_installed():
    plugins = [_fake_info(n) for n in ("newsvendor", "inventory", "industrial-benchmark")]
    with pytest.raises(DomainError) as ei:
        resolve("newsvendr", plugins)
    assert ei.value.message == "unknown domain 'newsvendr'"
    hint = ei.value.hint
    assert hint.startswith("did you mean newsvendor")
    assert "installed domains: newsvendor, inventory, industrial-benchmark" in hint
    assert "gym:<id>" in hint and "<module>:<callable>" in hint
    with pytest.raises(DomainError) as ei:
        resolve("zzzzzz", plugins)
    assert "did you mean" not in ei.value.hint and "installed domains: newsvendor" in ei.value.hint
    with pytest.raises(DomainError) as ei:
        resolve("newsvendor", [])
    assert "no domain plugins are installed" in ei.value.hint


def test_typo_in_a_plugin_name_with_a_colon_is_not_taken_for_a_module():
    plugins = [_fake_info(n) for n in ("dmc:walker-run", "dmc:cheetah-run")]
    with pytest.raises(DomainError) as ei:
        resolve("dmc:cheetah-rn", plugins)
    assert ei.value.message == "unknown domain 'dmc:cheetah-rn'"
    assert ei.value.hint.startswith("did you mean dmc:cheetah-run")
    # without a close plugin name it stays a module:callable error
    with pytest.raises(DomainError, match="cannot import module 'aac_nomod_xyz'"):
        resolve("aac_nomod_xyz:make", plugins)


@pytest.mark.parametrize("name", ["", "   "])
def test_empty_name(name):
    with pytest.raises(DomainError, match="empty domain name"):
        resolve(name, [])


# ----------------------------------------------------------------------------- gym:<id>
def test_gym_ids_resolve():
    dom = resolve("gym:Pendulum-v1", [])
    assert dom.name == "gym:Pendulum-v1"
    assert dom.distribution == "gymnasium" and dom.version == metadata.version("gymnasium")
    env = dom.make()
    try:
        assert env.spec.id == "Pendulum-v1"
        assert isinstance(env.action_space, gym.spaces.Box)
    finally:
        env.close()
    env = dom.make(g=5.0)  # env kwargs reach gym.make
    assert env.unwrapped.g == 5.0
    env.close()


def test_gym_id_typo_suggests_the_registered_id():
    with pytest.raises(DomainError, match="unknown gymnasium id 'Pendulum-v9'") as ei:
        resolve("gym:Pendulum-v9", [])
    assert "gym:Pendulum-v1" in ei.value.hint
    with pytest.raises(DomainError) as ei:
        resolve("gym:qqqqqqqqqqqqqqqqqqqq", [])
    assert "pprint_registry" in ei.value.hint


def test_gym_prefix_wins_over_plugins():
    assert resolve("gym:Pendulum-v1", [_fake_info("gym:Pendulum-v1", "aac-impostor")]).distribution == "gymnasium"


# ----------------------------------------------------------------------------- module:callable
def test_module_callable_sources(plugin_root):
    mod = write_module(plugin_root, ENV_CODE + textwrap.dedent('''
        from aactool.domains import Domain

        def make_env(**kw):
            return TinyEnv(**kw)

        class Factories:
            @staticmethod
            def build(size=3.0):
                return TinyEnv(size)

        ready = Domain(name="ready-made", description="d", make_env=TinyEnv)
        constant = 42
        def returns_junk():
            return "not an env"
        '''))
    dom = resolve(f"{mod}:make_env", [])
    assert dom.name == f"{mod}:make_env" and dom.defaults == DomainDefaults()
    assert dom.make(size=4.0).size == 4.0
    assert resolve(f"{mod}:Factories.build", []).make().size == 3.0
    assert resolve(f"{mod}:ready", []).name == "ready-made"  # a Domain is used as is
    assert resolve(f"{mod}:TinyEnv", []).make().size == 1.0  # a class is a callable too
    with pytest.raises(DomainError, match="is a int, not callable"):
        resolve(f"{mod}:constant", [])
    with pytest.raises(DomainError, match=f"module '{mod}' has no attribute 'nope'"):
        resolve(f"{mod}:nope", [])
    with pytest.raises(DomainError, match="cannot import module 'aac_nomod_xyz'"):
        resolve("aac_nomod_xyz:make", [])
    with pytest.raises(DomainError, match="returned str, not a gymnasium.Env"):
        resolve(f"{mod}:returns_junk", []).make()


# ----------------------------------------------------------------------------- Domain.make
def _domain(make_env, **kw):
    return Domain(name="d", description="", make_env=make_env, **kw)


def test_make_turns_kwarg_errors_into_domain_errors(plugin_root):
    mod = write_module(plugin_root, ENV_CODE)
    tiny = __import__(mod).TinyEnv
    with pytest.raises(DomainError, match=r"domain 'd' rejected env kwargs \{'colour': 1\}") as ei:
        _domain(tiny).make(colour=1)
    assert "env kwargs" in ei.value.hint
    with pytest.raises(DomainError, match="domain 'd': bad env kwargs .*size must be > 0"):
        _domain(tiny).make(size=-1)
    with pytest.raises(DomainError, match="not a gymnasium.Env"):
        _domain(lambda: object()).make()


def test_make_reports_missing_dependencies():
    def needs_box2d():
        raise gym.error.DependencyNotInstalled("Box2D is not installed")

    def needs_module():
        raise ModuleNotFoundError("No module named 'frob'", name="frob")

    with pytest.raises(DomainError, match="needs a package that is not installed: Box2D"):
        _domain(needs_box2d).make()
    with pytest.raises(DomainError, match="No module named 'frob'"):
        _domain(needs_module).make()


def test_make_passes_domain_errors_through_and_reports_runtime_errors():
    def raises_domain_error():
        raise DomainError("custom", "do this")

    def raises_runtime():
        raise RuntimeError("env bug")

    with pytest.raises(DomainError, match="^custom"):
        _domain(raises_domain_error).make()
    from aactool.errors import EnvFault
    with pytest.raises(EnvFault, match="make_env raised RuntimeError: env bug"):
        _domain(raises_runtime).make()
