"""acstudy.codegen: a compiled function and its virtual-machine fallback give CasADi's values."""

import casadi as ca
import numpy as np
import pytest

from acstudy.codegen import bind, compile_library


def functions():
    x = ca.SX.sym("x", 2)
    A = ca.SX.sym("A", 2, 2)
    return [ca.Function("acstudy_test_affine", [x, A], [ca.mtimes(A, x) + ca.sin(x)])]


def evaluate(bound):
    f = bound["acstudy_test_affine"]
    f.inputs[0][:] = [0.3, -1.2]
    f.inputs[1][:] = [1.0, 2.0, 3.0, 4.0]  # column-major [[1, 3], [2, 4]]
    f()
    return f.outputs[0].copy()


EXPECTED = np.array([[1.0, 3.0], [2.0, 4.0]]) @ [0.3, -1.2] + np.sin([0.3, -1.2])


def test_compiled_function_matches_the_closed_form(tmp_path, monkeypatch):
    monkeypatch.setenv("ACSTUDY_CACHE_DIR", str(tmp_path))
    library = compile_library(functions(), "acstudy_test")
    assert library is not None and library.exists()
    np.testing.assert_allclose(evaluate(bind(functions(), library)), EXPECTED, rtol=1e-15)


def test_missing_compiler_falls_back_to_the_virtual_machine(tmp_path, monkeypatch):
    monkeypatch.setenv("ACSTUDY_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    with pytest.warns(RuntimeWarning) as caught:
        library = compile_library(functions(), "acstudy_test")
    messages = [str(w.message) for w in caught]
    assert any("no-such-compiler" in m for m in messages)  # the failed compile, named
    assert any("virtual machine" in m for m in messages)  # what that means for the run
    assert library is None
    np.testing.assert_allclose(evaluate(bind(functions(), library)), EXPECTED, rtol=1e-15)


def test_a_library_is_found_by_its_functions_and_a_changed_constant_compiles_anew(tmp_path,
                                                                                  monkeypatch):
    monkeypatch.setenv("ACSTUDY_CACHE_DIR", str(tmp_path))
    first = compile_library(functions(), "acstudy_test")
    generated = []
    generate = ca.CodeGenerator.generate
    monkeypatch.setattr(ca.CodeGenerator, "generate",
                        lambda self, *args: generated.append(args) or generate(self, *args))
    assert compile_library(functions(), "acstudy_test") == first  # built apart, same graph
    assert generated == []  # found without generating its source
    x, A = ca.SX.sym("x", 2), ca.SX.sym("A", 2, 2)
    changed = [ca.Function("acstudy_test_affine", [x, A], [ca.mtimes(A, x) + ca.sin(x) + 1e-9])]
    library = compile_library(changed, "acstudy_test")
    assert library != first and len(generated) == 1
    np.testing.assert_allclose(evaluate(bind(changed, library)) - EXPECTED, 1e-9, rtol=1e-6)
