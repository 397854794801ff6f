"""The design models built step by step while the workers compute (acstudy.model_steps): a design
that uses no model is queued before any model is built, every other one as soon as its models
are, in study order; a model that fails fails only the designs that use it; the report
fragments come last, and one that fails is told and fails no design; a model builds in the
background, so that a step returns while it builds."""

import threading
import time
from types import SimpleNamespace

from acstudy.model_steps import POLL, ModelSteps


class Reporting:
    def __init__(self, name, fail=False):
        self.name, self.fail = name, fail

    def report(self, directory):
        if self.fail:
            raise RuntimeError("no figure")
        (directory / f"{self.name}.png").write_bytes(b"png")
        return f"model {self.name}\n"


class FakeWorkspace:
    """The part of a Workspace ModelSteps uses: models a; b (references a); c (reports, but its
    report fails); bad (cannot be built)."""

    def __init__(self, out_dir, log):
        self.out_dir, self.log = out_dir, log
        self.model_keys = {name: f"k{name}" for name in ("a", "b", "c", "bad")}
        self.study = SimpleNamespace(model_order=lambda: ["a", "b", "c", "bad"])
        self._built = {}

    def model(self, name):
        if name not in self._built:
            if name == "bad":
                raise ValueError("no trim")
            if name == "b":
                self.model("a")
            self.log.append(f"build {name}")
            self._built[name] = Reporting(name, fail=name == "c") if name != "a" else object()
        return self._built[name]

    def shared_entry(self, kind, name, key):
        return None


def test_designs_are_queued_as_their_models_are_built_then_the_fragments_written(tmp_path):
    log, said = [], []
    ws = FakeWorkspace(tmp_path, log)
    steps = ModelSteps(ws, [("uses b", {"a", "b"}), ("free", set()), ("uses bad", {"a", "bad"}),
                            ("uses c", {"c"})],
                       ready=lambda task: log.append(f"queue {task}"),
                       broken=lambda task, reason: log.append(f"fail {task}: {reason}"),
                       say=said.append, raise_if_disk_error=lambda exc: None)
    assert steps.step()  # a design queued per step
    assert log == ["queue free"]
    while steps.step():
        pass
    assert not steps.step()
    assert log == ["queue free", "build a", "build b", "queue uses b",
                   "fail uses bad: model 'bad' could not be built: ValueError: no trim",
                   "build c", "queue uses c"]
    assert (tmp_path / "models" / "b.md").read_text() == "<!-- model b kb -->\nmodel b\n"
    assert (tmp_path / "models" / "b.png").read_bytes() == b"png"
    assert not (tmp_path / "models" / "a.md").exists()  # not a ReportingModel
    assert not (tmp_path / "models" / "c.md").exists()
    failures = [m for m in said if m.kind == "step-failed"]
    assert [m.fields["name"] for m in failures] == ["model bad", "model c report"]
    assert "no figure" in failures[1]


def test_a_current_fragment_is_kept_and_its_model_built_only_when_a_design_uses_it(tmp_path):
    log = []
    ws = FakeWorkspace(tmp_path, log)
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "b.md").write_text("<!-- model b kb -->\nold\n")
    (tmp_path / "models" / "c.md").write_text("<!-- model c kc -->\nold\n")
    steps = ModelSteps(ws, [("uses a", {"a"})], ready=lambda task: log.append(f"queue {task}"),
                       broken=lambda task, reason: None, say=lambda m: None,
                       raise_if_disk_error=lambda exc: None)
    while steps.step():
        pass
    assert log == ["build a", "queue uses a"]  # b and c: fragments current, no design uses them
    assert (tmp_path / "models" / "b.md").read_text() == "<!-- model b kb -->\nold\n"


def test_a_step_returns_while_a_model_builds_and_the_design_is_queued_when_it_is_built(tmp_path):
    log, building, release = [], threading.Event(), threading.Event()

    class SlowWorkspace(FakeWorkspace):
        def model(self, name):
            if name == "a" and not release.is_set():
                building.set()
                release.wait(30.0)
            return super().model(name)

    callers = []
    steps = ModelSteps(SlowWorkspace(tmp_path, log), [("uses a", {"a"})],
                       ready=lambda task: (log.append(f"queue {task}"),
                                           callers.append(threading.current_thread())),
                       broken=lambda task, reason: None, say=lambda m: None,
                       raise_if_disk_error=lambda exc: None)
    for _ in range(3):  # each step gives way after POLL s while the build waits
        begun = time.monotonic()
        assert steps.step()
        assert time.monotonic() - begun < POLL + 1.0
    assert building.is_set() and log == []
    release.set()
    while steps.step():
        pass
    assert log[:2] == ["build a", "queue uses a"]
    assert callers == [threading.main_thread()]  # the callbacks run in the caller's thread
