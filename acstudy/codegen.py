"""CasADi functions code-generated to C, compiled once with the system compiler, called by ctypes.

The shared library is cached under ``user_cache_dir()/compiled``, named by a hash of the
functions' serialized graphs (``Function.serialize``: every node and constant, so a changed model
or parameter set compiles anew), CasADi's version, the code generator's options and the compiler
flags, and built once per machine (the C source is generated only to compile it):
a process that needs a library another one is compiling waits for it (the library's lock file,
whose modification time is its last use), and each build's time goes to stderr. Calls go straight through
ctypes into preallocated numpy buffers (about 1 us of overhead instead of about 30 us for a
CasADi Function call from Python). Without a compiler (or with ``compile=False``) the same
interface evaluates the CasADi functions in CasADi's virtual machine, with a warning.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from types import MappingProxyType

import casadi as ca
import numpy as np

from acstudy import atomic_path
from acstudy.cache import LOCK_SUFFIX, file_lock, mark_used
from acstudy.paths import compiled_dir

COMPILER_FLAGS = ("-O3", "-fPIC", "-shared")  # -O3: model evaluations ~2x faster than -O1
_GENERATOR_OPTIONS = MappingProxyType({"with_header": False, "casadi_int": "long long int"})


class NumericFunction:
    """Base of the two evaluators: fixed dense numpy input/output buffers.

    Write ``inputs[i][:]``, call ``f()``, read ``outputs[j]`` (flat, column-major for matrices).
    """

    def __init__(self, fn: ca.Function):
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise ValueError(f"{fn.name()}: input {i} must be dense")
        for i in range(fn.n_out()):
            if not fn.sparsity_out(i).is_dense():
                raise ValueError(f"{fn.name()}: output {i} must be dense")
        self.name = fn.name()
        self.inputs = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.outputs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]



class _VirtualMachine(NumericFunction):
    def __init__(self, fn: ca.Function):
        super().__init__(fn)
        self._fn = fn

    def __call__(self) -> None:
        args = [b.reshape(self._fn.size_in(i), order="F") for i, b in enumerate(self.inputs)]
        for out, value in zip(self.outputs, self._fn.call(args)):
            out[:] = np.asarray(value, dtype=float).ravel(order="F")


class _Compiled(NumericFunction):
    def __init__(self, fn: ca.Function, library: ctypes.CDLL):
        super().__init__(fn)
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(library, f"{self.name}_work")(*[ctypes.byref(s) for s in sizes])
        n_arg, n_res, n_iw, n_w = (max(s.value, 1) for s in sizes)
        real_p = ctypes.POINTER(ctypes.c_double)
        self._arg = (real_p * max(n_arg, len(self.inputs)))(
            *[b.ctypes.data_as(real_p) for b in self.inputs])
        self._res = (real_p * max(n_res, len(self.outputs)))(
            *[b.ctypes.data_as(real_p) for b in self.outputs])
        self._iw = np.zeros(n_iw, dtype=np.int64)
        self._w = np.zeros(n_w)
        self._library = library
        self._fn = getattr(library, self.name)
        self._fn.restype = ctypes.c_int
        int_p = ctypes.POINTER(ctypes.c_longlong)
        self._args = (self._arg, self._res, self._iw.ctypes.data_as(int_p),
                      self._w.ctypes.data_as(real_p), ctypes.c_int(0))

    def __call__(self) -> None:
        if self._fn(*self._args):
            raise RuntimeError(f"compiled function {self.name} failed")


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


class _CompileError(RuntimeError):
    """The C compiler refused the generated source (its stderr)."""


def _library(functions: list[ca.Function], stem: str) -> Path | None:
    """Compile ``functions`` into one cached shared library; None without a compiler."""
    compiler = _compiler()
    if compiler is None:
        return None
    target = compiled_dir() / f"{stem}-{_key(functions)}.so"
    lock = target.with_suffix(LOCK_SUFFIX)
    if target.exists():
        mark_used(lock)
        return target
    with file_lock(lock, on_wait=lambda: _say(f"waiting for another process compiling "
                                              f"{target.name}")):
        if not target.exists():
            with tempfile.TemporaryDirectory() as tmp:
                cg = ca.CodeGenerator(f"{stem}.c", dict(_GENERATOR_OPTIONS))
                for fn in functions:
                    cg.add(fn)
                cg.generate(tmp + os.sep)
                try:
                    _compile(compiler, Path(tmp, f"{stem}.c"), target)
                except _CompileError as exc:
                    warnings.warn(f"compiling {stem} failed ({compiler}): {exc}",
                                  RuntimeWarning, stacklevel=3)
                    return None
    mark_used(lock)
    return target


def _key(functions: list[ca.Function]) -> str:
    """The library's name suffix: a hash of what its C source is generated from (module doc).
    Serializing the A/C plant's functions takes a third of the time generating their source
    (0.22-0.30 s against 0.69-0.70 s, 23 MB, measured): each process that loads the library
    pays it."""
    digest = hashlib.sha256()
    for part in (ca.__version__, json.dumps(dict(_GENERATOR_OPTIONS), sort_keys=True),
                 " ".join(COMPILER_FLAGS), *(fn.serialize() for fn in functions)):
        digest.update(part.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:20]


def _say(message: str) -> None:
    print(f"acstudy: {message}", file=sys.stderr, flush=True)


def _compile(compiler: str, source: Path, target: Path) -> None:
    """Compile ``source`` into the library ``target`` atomically; _CompileError if refused."""
    _say(f"compiling {target.name} ({compiler} {' '.join(COMPILER_FLAGS)}, once per machine)")
    begun = time.monotonic()
    with atomic_path(target, mode=0o777) as partial:
        try:
            result = subprocess.run([compiler, *COMPILER_FLAGS, str(source), "-o",
                                     str(partial), "-lm"], capture_output=True, text=True)
        except OSError as exc:  # e.g. CC names a program that does not exist
            raise _CompileError(str(exc)) from exc
        if result.returncode != 0:
            raise _CompileError(result.stderr[-2000:])
    _say(f"compiled {target.name} in {time.monotonic() - begun:.1f} s")


def compile_library(functions: list[ca.Function], stem: str, compile: bool = True) -> Path | None:
    """The cached compiled library of ``functions``; None (with a warning if ``compile``) when
    there is no working compiler."""
    path = _library(functions, stem) if compile else None
    if path is None and compile:
        warnings.warn(f"no working C compiler: {stem} runs uncompiled in CasADi's virtual "
                      "machine (much slower)", RuntimeWarning, stacklevel=2)
    return path


def bind(functions: list[ca.Function], library: Path | None) -> dict[str, NumericFunction]:
    """Name -> NumericFunction with fresh buffers (compiled if ``library``, else CasADi's VM)."""
    if library is None:
        return {fn.name(): _VirtualMachine(fn) for fn in functions}
    handle = ctypes.CDLL(str(library))
    return {fn.name(): _Compiled(fn, handle) for fn in functions}
