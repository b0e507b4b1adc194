"""The small-chain fast path: the start, Newton and the answer's contact state as compiled CasADi calls.

For a short chain the numerical work of a solve is a few microseconds; what
costs is the Python around it. Here everything a solve needs is a CasADi
function of one structure, built once:

1. ``start(p)``: the expansion start of ``methods.start`` written symbolically
   (temperatures linear between the walls, radii expanded at them, overlaps
   in proportion to the law's compliance and scaled to close the gap, which
   for a power law is exactly the force the expanded chain carries),
2. Newton without line search from there (CasADi's rootfinder ``fast_newton``,
   or, from generated C, its step ``newton_step``),
3. ``state(z, p)``: (w, T) and the full contact state (``chain.contact_state``,
   the same law code) at the answer, which the verifier judges.

They are called through CasADi's ``FunctionBuffer`` on arrays allocated once:
a plain Python call of a CasADi function converts numpy to DM and back, which
for N = 10 costs more than the work itself (measured: 18 us for a trivial
function, 0.15 us through its buffer).

Where a C compiler is found, a chain of up to ``NATIVE_MAX_N`` particles
solved ``NATIVE_AFTER`` times gets the three functions generated as C
(CasADi's code generator), compiled in a background thread and kept on disk
(``_cache_dir``); the next solve loads them, and Newton runs as a loop of
compiled steps with the rootfinder's own tests (``abstol`` on the residual,
``abstolStep`` on the step). For N = 10 that takes the CasADi part of a solve
from about 15 us to about 6 us (measured on its own). Without a compiler (or
with ``THERMOOPT_NATIVE=0``) the same functions keep running in CasADi's
virtual machine.

The verifier then judges the answer's full per-particle residual from that
contact state, as it does every answer; anything it rejects goes to the
general path of ``auto``. Needs (``fastpaths.COMPILED``): a chain with an
elastic power law and constant properties, and at most ``MAX_N`` particles.
"""
from __future__ import annotations

import functools
import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import threading

import casadi as ca
import numpy as np

from . import chain
from .batch import casadi_lock
from .model import ChainModel
from .system import ABSTOL_STEP

#: Chains up to this length take the compiled path: through the buffers it beats the general
#: Newton path up to ``methods.AUTO_NEWTON_MAX_N`` (measured, N = 100: 0.25 ms against 0.5 ms;
#: N = 400: 0.74 ms against 1.1 ms).
MAX_N = 400

#: The contact-state fields (``chain.contact_state``) the compiled state function returns, in its order.
STATE_FIELDS = ("gamma", "a", "F", "G", "Q", "R", "R_star", "E_star", "energy")

#: Environment variable: ``0`` turns the generated C code off.
NATIVE_ENV = "THERMOOPT_NATIVE"
#: Seconds a compile of one structure may take before the virtual machine is used instead.
COMPILE_TIMEOUT = 300
#: A structure's C code is built after this many compiled solves of it, in the background (measured:
#: 1-6 s of compiler for N = 10-30 under load, 30 s for N = 100): a structure solved a few times never
#: waits for a compiler, and one solved many times (a benchmark, a study) soon runs the C code.
NATIVE_AFTER = 20
#: Generated C code only for chains up to this length: the compiler's time grows with the square of N
#: (measured under load: 1.3 s at N = 10, 6 s at N = 30, 30 s at N = 100), and beyond a few dozen
#: particles the numeric work outweighs the calls the C code saves.
NATIVE_MAX_N = 16


class Compiled:
    """The start, Newton and the contact state of one small chain structure, as CasADi functions.

    They run in CasADi's virtual machine until the structure's generated C code is loaded: its build
    starts (in the background) at the ``NATIVE_AFTER``-th call, and the call after it has finished
    switches over. The buffers are shared by every call: ``__call__`` holds ``casadi_lock`` (as every
    CasADi call in thermoopt does), and what it returns is copied out of them.
    """

    def __init__(self, model: ChainModel, tol: float, max_iter: int):
        n = model.n
        self.model, self.tol, self.max_iter = model, tol, max_iter
        self.start, self._step_fn, self.state = _functions(model)
        self.rootfinder = model.casadi.rootfinder("fast_newton", tol, max_iter)
        self.native = False
        self.calls = 0
        self._may_go_native = native_enabled() and n <= NATIVE_MAX_N
        sizes, self._law_keys = _layout(model)
        ends = np.cumsum([m for _, m in sizes])
        self._slices = {k: slice(int(e - m), int(e)) for (k, m), e in zip(sizes, ends)}
        self._p = np.zeros(model.casadi.n_p)
        self._z0 = np.zeros(2 * n)
        self._z = np.zeros(2 * n)
        self._step = np.zeros(2 * n + 2)  # the stepped z, |r(z)|_inf and |dz|_inf
        self._out = np.zeros(int(ends[-1]))
        self._buffers = []
        self._run_start = self._bind(self.start, (self._p,), self._z0)
        self._run_newton = self._bind(self.rootfinder, (self._z0, self._p), self._z)
        self._run_state = self._bind(self.state, (self._z, self._p), self._out)

    def _bind(self, fn: ca.Function, args: tuple, out: np.ndarray):
        """A no-argument call of ``fn`` reading ``args`` and writing ``out`` in place; its buffer is kept."""
        buf, run = fn.buffer()
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a))
        buf.set_res(0, memoryview(out))
        self._buffers.append(buf)
        return buf, run

    def use_native(self, wait: float = 0.0) -> bool:
        """Switch to the generated C code if its build has finished (start it if it has not; wait up to
        ``wait`` s for it); True if the C code runs now. Call with ``casadi_lock`` held."""
        if not self.native and self._may_go_native:
            functions = native(self.model, wait)
            build = _BUILDS.get(self.model)
            if functions is None and (build is None or build.failed):  # no compiler, or it failed: never again
                self._may_go_native = False
            if functions is not None:
                start, step, state = functions
                self._run_start = self._bind(start, (self._p,), self._z0)
                self._run_step = self._bind(step, (self._z, self._p), self._step)
                self._run_state = self._bind(state, (self._z, self._p), self._out)
                self.native = True
        return self.native

    def __call__(self, p: np.ndarray) -> tuple[np.ndarray, int, np.ndarray, np.ndarray, dict]:
        """(z, iterations, w (m), T (K), contact state) that Newton reached from the expansion start for
        parameters ``p``; the contact state is ``chain.contact_state(w, T, P)``'s dict, evaluated by CasADi.

        Raises RuntimeError where a CasADi function fails (e.g. a singular Jacobian)."""
        with casadi_lock():
            self.calls += 1
            if self._may_go_native and not self.native and self.calls >= NATIVE_AFTER:
                self.use_native()
            self._p[:] = p
            _run(self._run_start)
            if self.native:
                iterations = self._newton()
            else:
                _run(self._run_newton)
                iterations = int(self._run_newton[0].stats().get("iter_count", 0) or 0)
            _run(self._run_state)
            z, out = self._z.copy(), self._out.copy()
        s = self._slices
        c = {k: out[s[k]] for k in STATE_FIELDS}
        c["law_constants"] = {k: out[s[k]] for k in self._law_keys}
        return z, iterations, out[s["w"]], out[s["T"]], c

    def _newton(self) -> int:
        """The rootfinder's iteration (``fast_newton``: its abstol and abstolStep tests, in its order) on the
        compiled step, from the start in ``_z0`` into ``_z``; the number of steps taken (as CasADi's
        ``iter_count``: 0 where the start is the answer)."""
        z, out, n2 = self._z, self._step, len(self._z)
        z[:] = self._z0
        run = self._run_step[1]
        for k in range(self.max_iter):
            run()
            norm = out[n2]
            if norm <= self.tol:  # converged: z is the answer
                return k
            if not math.isfinite(norm):  # as the rootfinder's failure: the general path decides
                raise RuntimeError("newton_step: the residual is not finite")
            if out[n2 + 1] <= ABSTOL_STEP:  # the step is below the rootfinder's abstolStep: stop before it
                return k
            z[:] = out[:n2]
        return self.max_iter


def _run(bound) -> None:
    """Evaluate a bound function; RuntimeError if CasADi reports a failure."""
    buf, run = bound
    run()
    if buf.ret():
        raise RuntimeError(f"a compiled chain function failed (flag {buf.ret()})")


def _prefix(model: ChainModel) -> str:
    """A C identifier naming the structure (its functions' names in generated code)."""
    key = f"n{model.n}_{int(model.perfect[0])}{int(model.perfect[1])}_{model.law.name}"
    return "thermoopt_" + "".join(ch if ch.isalnum() else "_" for ch in key)


def _layout(model: ChainModel) -> tuple[list[tuple[str, int]], tuple[str, ...]]:
    """((name, length) of each block of the state function's output, in order; the law constants' names)."""
    n = model.n
    law_keys = ("E_star", "R_star") + tuple(model.law.material_fields) + tuple(model.law.history)
    extra = tuple(k for k in law_keys if k not in STATE_FIELDS)
    sizes = [("w", n), ("T", n)] + [(k, n if k == "R" else n + 1) for k in STATE_FIELDS] + [(k, n + 1) for k in extra]
    return sizes, law_keys


@functools.lru_cache(maxsize=32)
def _functions(model: ChainModel) -> tuple[ca.Function, ca.Function, ca.Function]:
    """(start(p), newton_step(z, p), state(z, p)) of a small chain model, as CasADi functions.

    ``newton_step`` returns [z - J^-1 r; |r|_inf; |J^-1 r|_inf] (r: the scaled residual at z, J its
    Jacobian): the step of the rootfinder's Newton, for the loop in ``Compiled._newton``."""
    sys = model.casadi
    prefix = _prefix(model)  # the names are the symbols of the generated library
    start = ca.Function(f"{prefix}_start", [sys._p], [_symbolic_start(sys._P, model.n)])
    w, T = chain.split(sys._z, sys._P)
    c = chain.contact_state(w, T, sys._P)
    sizes, law_keys = _layout(model)
    blocks = {"w": w, "T": T, **{k: c[k] for k in STATE_FIELDS}, **c["law_constants"]}
    state = ca.Function(f"{prefix}_state", [sys._z, sys._p], [ca.vertcat(*[blocks[k] for k, _ in sizes])])
    rJ = ca.Function("residual_jacobian", [sys._z, sys._p], [sys._r, ca.jacobian(sys._r, sys._z)])
    z, p = ca.MX.sym("z", sys._z.shape[0]), ca.MX.sym("p", sys._p.shape[0])
    r, J = rJ(z, p)
    dz = ca.solve(J, r, "qr")  # CasADi's sparse QR: the linear solver its generated code uses
    step = ca.Function(f"{prefix}_newton_step", [z, p], [ca.vertcat(z - dz, ca.norm_inf(r), ca.norm_inf(dz))])
    return start, step, state


def _symbolic_start(P: dict, n: int):
    """Scaled unknowns of the expansion start as a CasADi expression of the parameters."""
    mc = chain.material_constants(P)
    X, L0 = mc["X"], mc["L0"]
    T = P["t_cold"] + (P["t_hot"] - P["t_cold"]) * X / L0
    th = chain.thermal_growth(P, T)
    R_star = chain.effective_radii(P["radius"] + th)
    law = chain.law_of(P)
    unit = law.overlap(1.0, {"E_star": mc["E_star"], "R_star": R_star})
    Rr, eps = P["radius"], P["strain"]
    need = eps * L0 + 2 * ca.sum1(th)
    half = unit[0] / 2 + ca.sum1(unit[1:-1]) + unit[-1] / 2 if n > 1 else unit[0] / 2 + unit[-1] / 2
    gamma = unit * (need / half)
    w1 = gamma[0] / 2 - th[0] - eps * Rr[0]
    if n > 1:
        steps = gamma[1:-1] - th[:-1] - th[1:] - eps * (Rr[:-1] + Rr[1:])
        w = w1 + ca.vertcat(0, ca.cumsum(steps))
    else:
        w = w1
    return ca.vec(ca.horzcat(w / P["ell"], (T - P["t_cold"]) / P["T_s"]).T)


@functools.lru_cache(maxsize=32)
def compiled(model: ChainModel, tol: float, max_iter: int) -> Compiled:
    """The cached compiled functions of a small chain model."""
    return Compiled(model, tol, max_iter)


# ------------------------------------------------------------------ generated C code
def native_enabled() -> bool:
    """False where ``THERMOOPT_NATIVE=0`` asks for CasADi's virtual machine only."""
    return os.environ.get(NATIVE_ENV, "1") != "0"


def _compiler() -> str | None:
    """The C compiler: ``$CC``, else cc, gcc or clang on the PATH; None if there is none."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        path = shutil.which(name) if name else None
        if path:
            return path
    return None


def _cache_dir() -> str:
    """Where compiled libraries are kept: ``$THERMOOPT_CACHE``, else the user's cache folder."""
    root = os.environ.get("THERMOOPT_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "thermoopt")
    return os.path.join(root, "native")


def _source(name: str, functions: tuple) -> tuple[str, str]:
    """(C source of ``functions`` as CasADi generates it, a hash of it with the compiler and CasADi version)."""
    with tempfile.TemporaryDirectory(prefix="thermoopt-cg-") as tmp:
        gen = ca.CodeGenerator(name + ".c", {"with_header": False})
        for f in functions:
            gen.add(f)
        gen.generate(tmp + os.sep)
        with open(os.path.join(tmp, name + ".c")) as fh:
            text = fh.read()
    key = hashlib.sha256((text + str(_compiler()) + ca.__version__).encode()).hexdigest()[:24]
    return text, key


def _compile(cc: str, text: str, lib: str) -> bool:
    """Compile C ``text`` into the shared library ``lib`` (atomically: another process may build the same);
    False if the compiler fails. Runs in a build thread: no CasADi calls here."""
    folder = os.path.dirname(lib)
    try:
        os.makedirs(folder, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=".build-", dir=folder) as tmp:
            source, built = os.path.join(tmp, "lib.c"), os.path.join(tmp, "lib.so")
            with open(source, "w") as fh:
                fh.write(text)
            # -O1: as fast as -O2 on this straight-line code (measured, N = 10: 1.8 us a step either way),
            # in half the compile time
            subprocess.run([cc, "-O1", "-shared", "-fPIC", "-o", built, source, "-lm"], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=COMPILE_TIMEOUT)
            os.replace(built, lib)
        return True
    except (OSError, subprocess.SubprocessError):
        return False


class _Build:
    """The generated library of one structure: on disk already, or being compiled by a daemon thread
    (a compiler run takes seconds; a solve must not wait for it, nor the interpreter's exit)."""

    def __init__(self, model: ChainModel):
        self.names = [f.name() for f in _functions(model)]
        self.lib: str | None = None
        self.failed = False
        self.done = threading.Event()
        cc = _compiler()
        try:
            text, key = _source(_prefix(model), _functions(model))
        except (OSError, RuntimeError):
            cc = None
        if cc is None:
            self.failed = True
            self.done.set()
            return
        lib = os.path.join(_cache_dir(), f"{_prefix(model)}-{key}.so")
        if os.path.exists(lib):
            self.lib = lib
            self.done.set()
            return

        def build():
            if _compile(cc, text, lib):
                self.lib = lib
            else:
                self.failed = True
            self.done.set()

        threading.Thread(target=build, name=f"thermoopt-cc-{_prefix(model)}", daemon=True).start()


_BUILDS: dict = {}


def native(model: ChainModel, wait: float = 0.0) -> tuple[ca.Function, ca.Function, ca.Function] | None:
    """(start, newton_step, state) of ``model`` loaded from its generated C library; None while the library
    is being built (waiting up to ``wait`` s for it), or where generated code is off (``THERMOOPT_NATIVE=0``),
    no C compiler is found or compiling failed (the functions then run in CasADi's virtual machine).
    Call with ``casadi_lock`` held."""
    if not native_enabled() or model.n > NATIVE_MAX_N:
        return None
    build = _BUILDS.get(model)
    if build is None:
        build = _BUILDS[model] = _Build(model)
    if not build.done.wait(wait) or build.lib is None:
        return None
    loaded = getattr(build, "functions", None)
    if loaded is None:
        try:
            loaded = tuple(ca.external(name, build.lib) for name in build.names)
        except RuntimeError:  # e.g. a library left by another CasADi: build a fresh one next time
            _BUILDS.pop(model, None)
            return None
        build.functions = loaded
    return loaded
