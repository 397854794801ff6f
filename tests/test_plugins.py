"""Plugin discovery through real entry points (dist-info folders on sys.path)."""

import os
import subprocess
import sys
import textwrap
import json

import pytest

from acstudy.plugins import UnknownComponent, load_registry
from acstudy.study import StudyError, validate_study


def make_distribution(root, dist, modules: dict[str, str], entry_points: dict[str, str],
                      declares: dict[str, dict[str, str]] | None = None):
    """Write an installed distribution: its modules and a dist-info with entry points
    (``declares``: group -> component name -> plugin module, e.g. "acstudy.controllers")."""
    info = root / f"{dist.replace('-', '_')}-1.2.3.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.2.3\n")
    sections = {"acstudy": entry_points, **(declares or {})}
    (info / "entry_points.txt").write_text("".join(
        f"[{group}]\n" + "".join(f"{name} = {module}\n" for name, module in eps.items())
        for group, eps in sections.items()))
    for module, source in modules.items():
        (root / f"{module}.py").write_text(textwrap.dedent(source))


GOOD = """
    from acstudy import hookimpl
    from acstudy_control.hold import Hold

    @hookimpl
    def acstudy_register_controllers(register):
        register("third-hold", Hold, summary="a third-party controller")
"""
IMPORT_ERROR = "import not_a_real_module\n"
MISSPELLED = """
    from acstudy import hookimpl

    @hookimpl
    def acstudy_register_controlers(register):
        pass
"""
DUPLICATE = """
    from acstudy import hookimpl
    from acstudy_control.hold import Hold

    @hookimpl
    def acstudy_register_controllers(register):
        register("pid", Hold)
"""
RAISES = """
    from acstudy import hookimpl

    @hookimpl
    def acstudy_register_plants(register):
        raise RuntimeError("license server unreachable")
"""


@pytest.fixture
def plugin_dir(tmp_path, monkeypatch):
    make_distribution(tmp_path, "good-plugin", {"good_plugin": GOOD}, {"good": "good_plugin"})
    make_distribution(tmp_path, "bad-import", {"bad_import": IMPORT_ERROR},
                      {"badimport": "bad_import"})
    make_distribution(tmp_path, "misspelled", {"misspelled": MISSPELLED},
                      {"misspelled": "misspelled"})
    make_distribution(tmp_path, "dup-plugin", {"dup_plugin": DUPLICATE}, {"dup": "dup_plugin"})
    make_distribution(tmp_path, "raiser", {"raiser": RAISES}, {"raiser": "raiser"})
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_builtin_components_registered():
    registry = load_registry()
    assert {"lti"} <= set(registry.components["plant"])
    assert {"pid", "hold"} <= set(registry.components["controller"])
    assert {"constant", "steps", "ramps", "pulse", "sine", "table"} <= \
        set(registry.components["signal"])
    assert {"iae", "itae", "max_abs_error", "settling_time", "iavu", "safety", "energy",
            "time_ratio"} <= set(registry.components["metric"])
    assert registry.get("controller", "pid").distribution == "acstudy"
    assert not registry.broken


def test_broken_plugins_are_isolated(plugin_dir):
    registry = load_registry()
    third = registry.get("controller", "third-hold")
    assert (third.distribution, third.version) == ("good-plugin", "1.2.3")
    broken = {b.plugin: b for b in registry.broken}
    assert "No module named 'not_a_real_module'" in broken["badimport"].error
    assert broken["badimport"].distribution == "bad-import"
    assert "acstudy_register_controlers" in broken["misspelled"].error
    assert "license server unreachable" in broken["raiser"].error
    # builtins still load
    assert "lti" in registry.components["plant"]


def test_duplicate_name_is_an_error_naming_both(plugin_dir):
    registry = load_registry()
    message = "controller 'pid' is registered by both acstudy (control) and dup-plugin (dup)"
    assert message in {b.error for b in registry.broken}
    with pytest.raises(UnknownComponent, match="registered by both"):
        registry.get("controller", "pid")


def test_plugins_command_lists_everything(plugin_dir):
    env = dict(os.environ, PYTHONPATH=f"{plugin_dir}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
               COLUMNS="200")
    result = subprocess.run([sys.executable, "-m", "acstudy.cli", "plugins"],
                            capture_output=True, text=True, env=env)
    assert result.returncode == 1, result.stderr  # some plugins are broken
    out = result.stdout
    assert "third-hold" in out and "good-plugin" in out and "1.2.3" in out
    assert "a third-party controller" in out
    assert "broken plugin badimport (bad-import 1.2.3)" in out
    assert "Traceback" not in out + result.stderr


MANY_HOOKS = """
    from acstudy import hookimpl
    from acstudy_control.hold import Hold
    from acstudy_lti.plant import LtiParams, LtiPlant

    @hookimpl
    def acstudy_register_metrics(register):
        raise ValueError("metric table missing")

    @hookimpl
    def acstudy_register_controllers(register):
        register("many-hold", Hold)

    @hookimpl
    def acstudy_register_plants(register):
        register("many-lti", LtiPlant, params=LtiParams)

    @hookimpl
    def acstudy_register_signals(register):
        register("many-constant", "acstudy.signals:constant",
                 params="acstudy.signals:ConstantParams")
"""
LAZY = """
    from acstudy import hookimpl

    @hookimpl
    def acstudy_register_controllers(register):
        register("lazy-hold", "acstudy_control.hold:Hold", summary="held")
        register("lazy-missing", "lazy_missing_module:Controller")
"""


def test_one_raising_hook_keeps_the_plugins_other_hooks(tmp_path, monkeypatch):
    make_distribution(tmp_path, "many-hooks", {"many_hooks": MANY_HOOKS}, {"many": "many_hooks"})
    monkeypatch.syspath_prepend(str(tmp_path))
    registry = load_registry()
    assert registry.get("controller", "many-hold").distribution == "many-hooks"
    assert registry.get("plant", "many-lti").params.__name__ == "LtiParams"
    constant = registry.get("signal", "many-constant")
    assert constant.factory(constant.params(value=2.5), None)(1.0) == 2.5
    [broken] = [b for b in registry.broken if b.plugin == "many"]
    assert broken.error == "acstudy_register_metrics raised ValueError: metric table missing"


def test_declared_plugin_is_imported_only_when_used(tmp_path, monkeypatch):
    make_distribution(tmp_path, "lazy-plugin", {"lazy_plugin": LAZY}, {"lazy": "lazy_plugin"},
                      {"acstudy.controllers": {"lazy-hold": "lazy_plugin",
                                               "lazy-missing": "lazy_plugin"}})
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "lazy_plugin", raising=False)
    registry = load_registry()
    assert "lazy_plugin" not in sys.modules
    assert {"lazy-hold", "lazy-missing", "pid"} <= set(registry.names("controller"))
    assert "lazy_plugin" not in sys.modules
    hold = registry.get("controller", "lazy-hold")
    assert "lazy_plugin" in sys.modules and (hold.summary, hold.plugin) == ("held", "lazy")
    assert hold.factory.__name__ == "Hold"
    registry.get("controller", "lazy-missing")  # its params model (none) imports
    with pytest.raises(UnknownComponent) as info:
        registry.get("controller", "lazy-missing", code=True)
    assert str(info.value) == (
        "controller 'lazy-missing' belongs to plugin lazy (lazy-plugin 1.2.3), which is "
        "installed but broken: importing controller 'lazy-missing' failed: "
        "ModuleNotFoundError: No module named 'lazy_missing_module'")


def test_unknown_component_of_a_broken_plugin_says_so(tmp_path, monkeypatch):
    make_distribution(tmp_path, "declared-bad", {"declared_bad": IMPORT_ERROR},
                      {"declbad": "declared_bad"}, {"acstudy.controllers": {"lqr": "declared_bad"}})
    make_distribution(tmp_path, "bad-import", {"bad_import": IMPORT_ERROR},
                      {"badimport": "bad_import"})
    monkeypatch.syspath_prepend(str(tmp_path))
    registry = load_registry()
    with pytest.raises(UnknownComponent) as info:
        registry.get("controller", "lqr")
    assert str(info.value) == (
        "controller 'lqr' belongs to plugin declbad (declared-bad 1.2.3), which is installed "
        "but broken: import failed: ModuleNotFoundError: No module named 'not_a_real_module'")
    with pytest.raises(UnknownComponent) as info:  # undeclared: the broken ones may provide it
        registry.get("plant", "my-plant")
    message = str(info.value)
    assert message.startswith("no plant plugin named 'my-plant' (installed: ")
    assert {"lti", "vcc-mbm"} <= set(message.split("(installed: ")[1].split(")")[0].split(", "))
    assert "installed but broken, and may provide it: badimport (bad-import 1.2.3): import " \
           "failed: ModuleNotFoundError" in message

    data = {"schema": 2, "name": "s", "plant": {"plugin": "lti"},
            "controllers": {"c": {"plugin": "lqr"}},
            "scenarios": {"x": {"duration": 1.0, "sample_time": 0.1}}}
    with pytest.raises(StudyError) as error:
        validate_study(data, tmp_path / "s.toml", registry)
    assert f"{tmp_path / 's.toml'}: controllers.c.plugin: controller 'lqr' belongs to plugin " \
           "declbad" in str(error.value)


def test_plugins_json_and_exit_code(plugin_dir):
    env = dict(os.environ, PYTHONPATH=f"{plugin_dir}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    result = subprocess.run([sys.executable, "-m", "acstudy.cli", "plugins", "--json"],
                            capture_output=True, text=True, env=env)
    assert result.returncode == 1, result.stderr
    listing = json.loads(result.stdout)
    third = next(c for c in listing["components"] if c["name"] == "third-hold")
    assert third == {"kind": "controller", "name": "third-hold", "plugin": "good",
                     "distribution": "good-plugin", "version": "1.2.3",
                     "summary": "a third-party controller"}
    broken = {b["plugin"]: b for b in listing["broken"]}
    assert {"badimport", "misspelled", "raiser", "dup"} <= set(broken)
    assert broken["badimport"]["distribution"] == "bad-import"


def test_plugins_check_passes_on_the_builtins():
    result = subprocess.run([sys.executable, "-m", "acstudy.cli", "plugins", "--check", "--json"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    listing = json.loads(result.stdout)
    assert listing["broken"] == []
    names = {(c["kind"], c["name"]) for c in listing["components"]}
    assert {("plant", "vcc-mbm"), ("controller", "hinf-lpv"), ("model_builder", "tp-polytope"),
            ("signal", "sc03-compressor-speed"), ("metric", "iae")} <= names
