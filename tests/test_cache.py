"""The design cache every study of a user shares: a second study declaring the same design loads
it, a changed declaration or a damaged entry makes it again, the results directory keeps its own
copy (readable when the shared cache is pruned), ``acstudy cache list``/``prune``, and two
processes that need one design or one compiled library at once make it once."""

import argparse
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import small_study, write_study

import acstudy
from acstudy import cli
from acstudy.cache import file_lock
from acstudy.cli_cache import cache_entries, design_cache_option
from acstudy.paths import DESIGN_CACHE_ENV, cached_json
from acstudy.plugins import load_registry
from acstudy.workspace import Workspace

#: a model builder and a controller that record each build and design in ``CALLS``
COUNTED = """
    from pathlib import Path

    import numpy as np
    from pydantic import BaseModel

    from acstudy import ModelRef, hookimpl
    from acstudy_control.hold import Hold

    CALLS = []

    class Table:
        def __init__(self, values):
            self.values = values

        def save(self, directory):
            np.save(Path(directory) / "table.npy", self.values)

    class Builder:
        def __init__(self, params):
            pass

        def build(self, context):
            CALLS.append("model")
            return Table(np.linspace(0.0, 1.0, 11))

        def load(self, directory):
            return Table(np.load(Path(directory) / "table.npy"))

    class Params(BaseModel):
        model: ModelRef
        gain: float = 1.0

    class Designed(Hold):
        def __init__(self, params, context):
            super().__init__(None, context)
            def design():
                CALLS.append("design")
                return {"K": params.gain * context.models[params.model].values}
            self.gain = context.design_cache(design)["K"]

    @hookimpl
    def acstudy_register_model_builders(register):
        register("table", Builder)

    @hookimpl
    def acstudy_register_controllers(register):
        register("designed", Designed, params=Params)
"""


@pytest.fixture
def counted(tmp_path, monkeypatch):
    """(the plugin's CALLS, a registry with it installed); a fresh shared design cache and
    user cache (``acstudy cache prune`` never sees the real compiled libraries)."""
    (tmp_path / "counted_plugin.py").write_text(textwrap.dedent(COUNTED))
    monkeypatch.syspath_prepend(str(tmp_path))
    import counted_plugin
    monkeypatch.setenv(DESIGN_CACHE_ENV, str(tmp_path / "designs"))
    monkeypatch.setenv("ACSTUDY_CACHE_DIR", str(tmp_path / "user"))
    counted_plugin.CALLS.clear()
    return counted_plugin.CALLS, load_registry(extra=(("counted", counted_plugin),))


def _workspace(tmp_path: Path, registry, name: str, out: str, gain: float = 1.0) -> Workspace:
    """A study ``name`` (its results in ``tmp_path/out``) with the counted model and design."""
    data = small_study(name=name, run={"seeds": [0]})
    data["models"] = {"table": {"plugin": "table"}}
    data["controllers"]["designed"] = {"plugin": "designed",
                                       "params": {"model": "table", "gain": gain}}
    path = write_study(tmp_path / f"{name}-{gain}.toml", data)
    return Workspace(data, path, tmp_path / out / name, registry)


def _designed(ws: Workspace) -> np.ndarray:
    """The gains of the counted controller and the PIs (made or loaded)."""
    return np.concatenate([ws.controller("designed", "step").gain,
                           ws.controller("pi", "step").kc, ws.controller("slow", "step").kc])


def _cached(results: Path, kind: str, name: str) -> Path:
    (path,) = (results / "cache" / kind).glob(f"{name}-*")
    return path


def test_a_second_study_declaring_the_same_design_loads_it(tmp_path, counted):
    calls, registry = counted
    first = _workspace(tmp_path, registry, "first", "out")
    table = np.linspace(0.0, 1.0, 11)
    assert np.array_equal(_designed(first), np.concatenate([table, [2.0], [0.5]]))  # the kp
    assert calls == ["model", "design"]
    second = _workspace(tmp_path, registry, "second", "elsewhere")
    assert np.array_equal(_designed(second), _designed(first))
    assert calls == ["model", "design"]  # neither built nor designed again
    results = tmp_path / "elsewhere" / "second"  # with its own copies
    assert np.array_equal(np.load(_cached(results, "models", "table") / "table.npy"), table)
    with np.load(_cached(results, "controllers", "designed")) as data:
        assert np.array_equal(data["K"], table)
    entries = {(e.kind, e.name): e for e in cache_entries(tmp_path / "designs",
                                                          tmp_path / "no-compiled")}
    assert set(entries) == {("model", "table"), ("controller", "designed"),
                            ("controller", "pi"), ("controller", "slow")}
    assert {e.study for e in entries.values()} == {"first"}  # the study that made them
    assert _cached(results, "controllers", "pi").stem.endswith(entries["controller", "pi"].key)


def test_a_changed_declaration_makes_only_what_depends_on_it(tmp_path, counted):
    calls, registry = counted
    _designed(_workspace(tmp_path, registry, "first", "out"))
    changed = _workspace(tmp_path, registry, "first", "other", gain=2.0)
    assert np.array_equal(changed.controller("designed", "step").gain,
                          2.0 * np.linspace(0.0, 1.0, 11))
    assert calls == ["model", "design", "design"]  # the model is the same one


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def test_a_damaged_shared_entry_is_made_again(tmp_path, counted):
    calls, registry = counted
    _designed(_workspace(tmp_path, registry, "first", "out"))
    shared = tmp_path / "designs"
    (model,) = (shared / "models").glob("*/table.npy")
    _truncate(model)  # damaged after it was written: its checksum no longer holds
    design = next(e for e in cache_entries(shared, tmp_path)
                  if e.name == "designed").path / ".complete"
    design.write_text("{")  # an unreadable record of the design's files
    _designed(_workspace(tmp_path, registry, "second", "fresh"))
    assert calls == ["model", "design", "model", "design"]
    assert np.array_equal(np.load(model), np.linspace(0.0, 1.0, 11))  # made good again
    _designed(_workspace(tmp_path, registry, "third", "third"))
    assert calls == ["model", "design", "model", "design"]


def test_a_run_keeps_its_designs_when_the_shared_cache_is_pruned(tmp_path, monkeypatch,
                                                                  capsys):
    monkeypatch.setenv("ACSTUDY_CACHE_DIR", str(tmp_path / "user"))  # not the real libraries
    path = write_study(tmp_path / "small.toml", small_study(run={"seeds": [0]}))
    assert cli.main(["run", str(path), "-o", str(tmp_path / "out"), "--design-cache",
                     str(tmp_path / "mine")]) == 0
    assert os.environ[DESIGN_CACHE_ENV] != str(tmp_path / "mine")  # restored after
    assert {e.name for e in cache_entries(tmp_path / "mine", tmp_path)} == {"pi", "slow"}
    assert cli.main(["cache", "prune", "--all", "--design-cache", str(tmp_path / "mine")]) == 0
    said = capsys.readouterr().out
    assert "removed controller pi of small" in said and "removed controller slow of small" in said
    assert cache_entries(tmp_path / "mine", tmp_path) == []
    results = acstudy.load(tmp_path / "out" / "small")
    assert results.controller("pi", "step").kc == pytest.approx([2.0])  # the declared kp
    assert results.controller("slow", "step").kc == pytest.approx([0.5])


def test_no_shared_cache_keeps_designs_in_the_results_directory(tmp_path, counted):
    calls, registry = counted
    off = argparse.Namespace(no_shared_cache=True, design_cache=None)
    with design_cache_option(off):
        ws = _workspace(tmp_path, registry, "first", "out")
        assert ws.shared_root is None
        _designed(ws)
    assert os.environ[DESIGN_CACHE_ENV] == str(tmp_path / "designs")  # restored after
    assert not (tmp_path / "designs").exists()
    _designed(_workspace(tmp_path, registry, "first", "again"))
    assert calls == ["model", "design"] * 2  # nothing was shared


def test_an_unwritable_shared_cache_is_told_and_skipped(tmp_path, counted, monkeypatch):
    calls, registry = counted
    (tmp_path / "a-file").write_text("")
    monkeypatch.setenv(DESIGN_CACHE_ENV, str(tmp_path / "a-file" / "designs"))
    with pytest.warns(RuntimeWarning, match="shared design cache cannot be written"):
        ws = _workspace(tmp_path, registry, "first", "out")
    assert ws.shared_root is None
    assert np.array_equal(ws.controller("designed", "step").gain, np.linspace(0.0, 1.0, 11))
    assert calls == ["model", "design"]


def _age(entry, days: float) -> None:
    then = time.time() - days * 86400
    os.utime(entry.path, (then, then))
    if entry.lock.exists():
        os.utime(entry.lock, (then, then))


def test_prune_removes_what_it_says(tmp_path, counted, capsys):
    calls, registry = counted
    compiled = tmp_path / "user" / "compiled"
    compiled.mkdir(parents=True)
    (compiled / "vcc_mbm-0123456789abcdef0123.so").write_bytes(b"\0" * 2000)
    _designed(_workspace(tmp_path, registry, "first", "out"))
    entries = cache_entries(tmp_path / "designs", compiled)
    assert [(e.kind, e.name) for e in entries][-1] == ("compiled", "vcc_mbm")
    old = {e.path for e in entries if e.name in ("designed", "vcc_mbm")}
    for entry in entries:
        if entry.path in old or entry.name == "pi":
            _age(entry, 40)
    ws = _workspace(tmp_path, registry, "first", "out")
    assert ws.controller("pi", "step").kc == pytest.approx([2.0])  # pi used again (its copy)
    assert cli.main(["cache", "list"]) == 0
    listing = capsys.readouterr().out.splitlines()
    assert listing[0].split() == ["kind", "name", "study", "key", "size", "created", "last",
                                  "used"]
    computed = [e for e in cache_entries(None, compiled, tmp_path / "user")
                if e.kind == "computed"]  # import scans (the test below)
    assert len(listing) == 1 + 5 + bool(computed) + 1
    assert listing[-1].startswith(f"{5 + len(computed)} entries")

    assert cli.main(["cache", "prune", "--older-than", "30", "--dry-run"]) == 0
    said = capsys.readouterr().out
    assert said.count("would remove") == 3 and "would remove 2 entries" in said
    assert {e.path for e in cache_entries(tmp_path / "designs", compiled)} == {
        e.path for e in entries}  # a dry run removes nothing
    assert cli.main(["cache", "prune", "--older-than", "30"]) == 0
    said = capsys.readouterr().out
    assert "removed controller designed of first" in said
    assert "removed compiled vcc_mbm" in said
    left = cache_entries(tmp_path / "designs", compiled)
    assert {e.path for e in left} == {e.path for e in entries} - old
    assert not any(p.exists() for p in old)

    held = next(e for e in left if e.name == "pi")
    with file_lock(held.lock):  # being made (or waited for) by another process
        assert cli.main(["cache", "prune", "--all"]) == 0
    said = capsys.readouterr().out
    assert "kept controller pi" in said and said.splitlines()[-1].endswith("1 in use kept")
    assert [e.path for e in cache_entries(tmp_path / "designs", compiled)] == [held.path]
    assert cli.main(["cache", "prune"]) == 2  # neither --older-than nor --all
    assert "--older-than DAYS or --all" in capsys.readouterr().err


DESIGNER = """
import sys, time
from pathlib import Path
import numpy as np
from acstudy.cache import SharedEntry, design_cache

root, log, out, release = (Path(a) for a in sys.argv[1:5])
def build():
    with open(log, "a") as handle:
        handle.write("designing\\n")
    while not release.exists():  # a long design
        time.sleep(0.05)
    return {"K": np.arange(4.0)}
entry = SharedEntry(root, "controllers", "0123456789abcdef", "k", "race")
design = design_cache(out / "cache" / "k-0123456789abcdef.npz", build, entry)
print(design["K"].tolist())
"""


def _wait_for(path: Path) -> None:
    deadline = time.monotonic() + 120
    while not path.exists():
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def test_two_processes_that_need_one_design_make_it_once(tmp_path):
    script = tmp_path / "designer.py"
    script.write_text(DESIGNER)
    log, release = tmp_path / "log", tmp_path / "release"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))

    def start(name: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, script, tmp_path / "designs", log,
                                 tmp_path / name, release], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env)
    first = start("a")
    _wait_for(log)  # the first one is designing
    second = start("b")
    told = second.stderr.readline()  # it finds the design being made
    release.touch()  # the first one's design ends
    (out_1, err_1), (out_2, err_2) = (p.communicate(timeout=120) for p in (first, second))
    assert [p.returncode for p in (first, second)] == [0, 0], err_1 + err_2
    assert told.startswith("acstudy: waiting for another process making controller k ")
    assert log.read_text() == "designing\n"  # the second waited, then loaded the first's
    assert out_1 == out_2 == "[0.0, 1.0, 2.0, 3.0]\n"
    for name in ("a", "b"):
        with np.load(tmp_path / name / "cache" / "k-0123456789abcdef.npz") as data:
            assert np.array_equal(data["K"], np.arange(4.0))


COMPILER = """
import casadi as ca
from acstudy.codegen import bind, compile_library
x = ca.SX.sym("x")
fn = ca.Function("cube", [x], [x ** 3])
library = compile_library([fn], "acstudy_cube")
f = bind([fn], library)["cube"]
f.inputs[0][:] = 2.0
f()
print(library, f.outputs[0][0])
"""


def test_two_processes_that_need_one_library_compile_it_once(tmp_path):
    release = tmp_path / "release"
    slow_cc = tmp_path / "slow-cc"  # a compiler that runs until released, at least 1 s
    slow_cc.write_text(f'#!/bin/sh\nsleep 1\nwhile [ ! -e {release} ]; do sleep 0.05; done\n'
                       'exec gcc "$@"\n')
    slow_cc.chmod(0o755)
    script = tmp_path / "compiler.py"
    script.write_text(COMPILER)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), CC=str(slow_cc),
               ACSTUDY_CACHE_DIR=str(tmp_path / "user"))

    def start() -> subprocess.Popen:
        return subprocess.Popen([sys.executable, script], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env)
    first = start()
    assert first.stderr.readline().startswith("acstudy: compiling acstudy_cube-")
    second = start()
    told = second.stderr.readline()
    release.touch()
    (out_1, err_1), (out_2, err_2) = (p.communicate(timeout=120) for p in (first, second))
    assert out_1 == out_2 and out_1.endswith(" 8.0\n")  # 2 cubed, from one library
    assert told.startswith("acstudy: waiting for another process compiling acstudy_cube-")
    assert err_2 == ""  # and it did not compile
    seconds = float(err_1.split(" in ")[-1].split(" s")[0])
    assert 1.0 <= seconds < 120.0  # the build's time, the compiler's wait included
    assert len(list((tmp_path / "user" / "compiled").glob("acstudy_cube-*.so"))) == 1


def test_a_model_report_is_drawn_once_and_copied_to_each_results_directory(tmp_path):
    from acstudy.cache import SharedEntry, cached_report
    drawn = []

    def report(folder: Path) -> str:
        drawn.append(folder)
        (folder / "envelope-1234.png").write_bytes(b"figure")
        return "![envelope](envelope-1234.png)\n"
    shared = SharedEntry(tmp_path / "shared", "models", "abc-report", "grid", "study")
    texts = [cached_report(tmp_path / name / "models", report, shared) for name in ("a", "b")]
    assert len(drawn) == 1 and texts[0] == texts[1] == "![envelope](envelope-1234.png)\n"
    for name in ("a", "b"):
        assert (tmp_path / name / "models" / "envelope-1234.png").read_bytes() == b"figure"
    (shared.directory / "envelope-1234.png").write_bytes(b"damaged")
    assert cached_report(tmp_path / "c" / "models", report, shared) == texts[0]
    assert len(drawn) == 2  # a damaged entry is drawn again
    assert (tmp_path / "c" / "models" / "envelope-1234.png").read_bytes() == b"figure"


def test_computed_values_are_listed_by_folder_and_pruned_unless_used(tmp_path, monkeypatch,
                                                                     capsys):
    """Import scans and property tables: one listing line per folder; a value read within the
    limit (paths.cached_json marks its use) is kept, an unused one removed, then remade."""
    monkeypatch.setenv("ACSTUDY_CACHE_DIR", str(tmp_path / "user"))
    monkeypatch.setenv(DESIGN_CACHE_ENV, "off")
    assert cached_json("imports", "read", lambda: ["a"], lambda v: True) == ["a"]
    assert cached_json("imports", "unused", lambda: ["b"], lambda v: True) == ["b"]
    table = tmp_path / "user" / "properties" / "R134a-0123.npz"
    table.parent.mkdir()
    table.write_bytes(b"\0" * 3000)
    for path in (tmp_path / "user").rglob("*.*"):
        then = time.time() - 40 * 86400
        os.utime(path, (then, then))
    assert cached_json("imports", "read", lambda: ["other"], lambda v: True) == ["a"]  # used
    assert cli.main(["cache", "list"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()]
    assert [row[:5] for row in rows[1:-1]] == [["computed", "imports", "-", "2", "files"],
                                               ["computed", "properties", "-", "1", "files"]]
    assert rows[-1][:2] == ["3", "entries,"]
    assert cli.main(["cache", "prune", "--older-than", "30"]) == 0
    said = capsys.readouterr().out
    assert "removed computed imports: 1 files" in said
    assert "removed computed properties: 1 files (3.0 kB)" in said
    assert sorted(p.name for p in (tmp_path / "user").rglob("*.*")) == ["read.json"]
    assert cached_json("imports", "unused", lambda: ["again"], lambda v: True) == ["again"]
