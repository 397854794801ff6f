"""Plugin discovery through real entry points (dist-info folders on sys.path)."""

import os
import subprocess
import sys
import textwrap

import pytest

from acstudy.plugins import UnknownComponent, load_registry


def make_distribution(root, dist, modules: dict[str, str], entry_points: dict[str, str]):
    """Write an installed distribution: its modules and a dist-info with entry points."""
    info = root / f"{dist.replace('-', '_')}-1.2.3.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.2.3\n")
    lines = "\n".join(f"{name} = {module}" for name, module in entry_points.items())
    (info / "entry_points.txt").write_text(f"[acstudy]\n{lines}\n")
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
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "third-hold" in out and "good-plugin" in out and "1.2.3" in out
    assert "a third-party controller" in out
    assert "broken plugin badimport (bad-import 1.2.3)" in out
    assert "Traceback" not in out + result.stderr
