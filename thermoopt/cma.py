"""The conventional continuum approach (CMA) of MODEL.md: a 1-D thermoelastic bar.

The packed bed between the walls is a bar in uniaxial strain whose moduli
depend on the stress as effective medium theory says (MODEL.md, (25)-(27)).
Equilibrium makes the stress uniform, hence the effective conductivity, hence
a temperature linear in the reference coordinate X; requiring the local
strains to add up to the applied strain gives everything in closed form:

    sigma = c_sigma * C_n * (3/5 eps + alpha (T_mean - T_ref))^(3/2)    (28)
    k~    = f * k * (6 sigma / C_n)^(1/3)          f = 1, 0.9454 or 0.8278
    Q     = k~ (2R)^2 dT / L                       L = (1 - eps) L0
    u(X)  = eps X + 5/6 alpha dT X (1 - X / L0)

with C_n = 2 E / (1 - nu^2) and T_mean = (T_w1 + T_w2) / 2. SI units
(m, Pa, K, N, W). The CMA has no wall resistance: it holds the bar's ends at
the wall temperatures whatever h_w is (a result says so when h_w is finite).
The numpy functions here accept arrays, so a study can evaluate a grid at once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Real
from typing import Any

import numpy as np

from .chain import reference_centres
from .io import JsonOutput
from .errors import ContactLost, InvalidScene

#: Packing of the paper's studies: simple cubic, solid fraction pi/6, coordination 6.
PHI = math.pi / 6
Z = 6

#: The stress constant c_sigma of (28): the paper's printed value, and the one
#: obtained by integrating (26)-(27) exactly (MODEL.md, "Continuum approach").
C_SIGMA: dict[str, float] = {
    "paper": PHI * Z * math.sqrt(3 / (32 * math.pi**2)),  # = sqrt(3/32) = 0.306 for simple cubic
    "derived": PHI * Z / (6 * math.pi),                    # = 1/6 for simple cubic
}

#: Prefactor of each effective-conductivity fit, k~ = f k (6 sigma / C_n)^(1/3).
CONDUCTIVITY: dict[str, float] = {"batchelor": 1.0, "chan-tien": 0.9454, "siu-lee": 0.8278}

#: Human-readable names of the fits, for legends.
CONDUCTIVITY_LABEL = {"batchelor": "Batchelor-O'Brien", "chan-tien": "Chan-Tien", "siu-lee": "Siu-Lee"}


# ------------------------------------------------------------ closed forms
def normal_modulus(E, nu):
    """C_n = 2 E / (1 - nu^2) (Pa), eq. (25)."""
    return 2 * np.asarray(E, dtype=float) / (1 - np.asarray(nu, dtype=float) ** 2)


def bracket(strain, alpha, t_mean, t_ref):
    """3/5 eps + alpha (T_mean - T_ref): the uniform strain measure of (28); <= 0 is tension."""
    return 0.6 * np.asarray(strain, dtype=float) + np.asarray(alpha, dtype=float) * (np.asarray(t_mean) - t_ref)


def stress(strain, alpha, t_mean, t_ref, C_n, c_sigma):
    """Uniform compressive stress sigma (Pa), eq. (28).

    Raises ContactLost where the bracket is <= 0 (the bar would be in tension).
    """
    b = bracket(strain, alpha, t_mean, t_ref)
    if not np.all(b > 0):
        raise ContactLost(f"CMA: the bar is in tension (3/5 eps + alpha (T_mean - t_ref) = {np.min(b):.3g} <= 0)",
                          contact=None, model="cma")
    return c_sigma * C_n * b**1.5


def effective_conductivity(sigma, k, C_n, factor: float = 1.0):
    """k~ = factor * k * (6 sigma / C_n)^(1/3) (W/(m K)); factor 1 is Batchelor and O'Brien."""
    return factor * np.asarray(k, dtype=float) * np.cbrt(6 * np.asarray(sigma, dtype=float) / C_n)


def displacement(X, strain, alpha, dT, L0):
    """u(X) = eps X + 5/6 alpha dT X (1 - X/L0) (m): positive as the moving wall advances.

    The local strain is eps - 5/3 alpha dT (X/L0 - 1/2): hotter parts are
    less compressed, so that the stress stays uniform.
    """
    X = np.asarray(X, dtype=float)
    return strain * X + 5.0 / 6.0 * alpha * dT * X * (1 - X / L0)


def temperature(X, t_cold, t_hot, L0):
    """T(X) (K), linear in the reference coordinate between the wall temperatures."""
    return t_cold + (t_hot - t_cold) * np.asarray(X, dtype=float) / L0


def nondimensional(u):
    """(u_m - u_1) / (u_N - u_1) along axis 0; zeros for a single particle."""
    u = np.asarray(u, dtype=float)
    if u.shape[0] < 2:
        return np.zeros_like(u)
    return (u - u[0]) / (u[-1] - u[0])


# ------------------------------------------------------------ options
def resolve_c_sigma(value: Any) -> tuple[float, str]:
    """(numeric constant, name) for 'paper', 'derived' or a positive number."""
    if isinstance(value, str):
        key = value.strip().lower()
        if key not in C_SIGMA:
            raise InvalidScene(f"cma.c_sigma = {value!r}; allowed: {', '.join(C_SIGMA)} or a number > 0",
                               key="cma.c_sigma")
        return C_SIGMA[key], key
    if isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value) and value > 0:
        return float(value), "custom"
    raise InvalidScene(f"cma.c_sigma = {value!r}; allowed: {', '.join(C_SIGMA)} or a number > 0",
                       key="cma.c_sigma")


def resolve_conductivity(value: Any) -> str:
    key = str(value).strip().lower() if isinstance(value, str) else None
    if key not in CONDUCTIVITY:
        raise InvalidScene(f"cma.conductivity = {value!r}; allowed: {', '.join(CONDUCTIVITY)}",
                           key="cma.conductivity")
    return key


def _single_material(scene) -> None:
    tabled = [f for f, _ in getattr(scene, "tables", ())]
    if tabled:
        raise InvalidScene(f"the continuum model (CMA) takes constant properties, but this chain tabulates "
                           f"{', '.join(tabled)} against T; allowed: constants (model.properties = 'constant') "
                           "for --model cma", key="model.properties")
    names = sorted(set(scene.material_names))
    if len(names) > 1 or not scene.uniform:
        what = "materials " + ", ".join(names) if len(names) > 1 else "particles with different radii or constants"
        raise InvalidScene(f"the continuum model (CMA) describes one material, but the chain has {what}; "
                           "allowed: a single chain.material (and one radius) for --model cma",
                           key="chain.materials" if len(names) > 1 else "chain.radius")


# ------------------------------------------------------------ result
@dataclass
class CmaResult(JsonOutput):
    """The continuum answer for one scene.

    Chain: ``force`` (N, = sigma (2R)^2), ``heat`` (W, hot wall to cold
    wall), ``stress`` (Pa), ``k_eff`` (W/(m K), = k~). Fields at the reference
    centres X_m (m), cold wall first: ``T`` (K), ``u`` (m), ``u_nd``, and
    ``x`` = X - u (m). ``c_sigma`` is the constant used and ``c_sigma_name``
    its name ('paper', 'derived' or 'custom'); ``conductivity`` names the fit;
    ``bracket`` is 3/5 eps + alpha (T_mean - T_ref).
    """

    scene: Any
    force: float
    heat: float
    stress: float
    k_eff: float
    c_sigma: float
    c_sigma_name: str
    conductivity: str
    bracket: float
    X: np.ndarray
    T: np.ndarray
    u: np.ndarray
    u_nd: np.ndarray
    x: np.ndarray
    warnings: list = field(default_factory=list)
    converged: bool = True
    model: str = "cma"
    status: str = "CONVERGED"  # a closed form: nothing to verify

    def to_dict(self) -> dict:
        """The JSON object of INTERFACE.md, with the keys that apply to a continuum."""
        lst = lambda a: [float(v) for v in a]
        return {
            "converged": True, "status": self.status, "model": "cma", "method": "cma:closed-form",
            "force": float(self.force), "heat": float(self.heat), "stress": float(self.stress),
            "k_eff": float(self.k_eff),
            "c_sigma": float(self.c_sigma), "c_sigma_name": self.c_sigma_name, "conductivity": self.conductivity,
            "particles": {"X": lst(self.X), "x": lst(self.x), "T": lst(self.T), "u": lst(self.u),
                          "u_nd": lst(self.u_nd)},
            "warnings": list(self.warnings),
        }

    def summary(self) -> str:
        s = self.scene
        lines = [
            f"{s.title or 'scene'}: {s.describe()}",
            f"continuum approach (CMA), closed form: c_sigma = {self.c_sigma:.6g} ({self.c_sigma_name}), "
            f"conductivity {CONDUCTIVITY_LABEL.get(self.conductivity, self.conductivity)}",
            f"  force  F     = {self.force:.6g} N",
            f"  heat   Q     = {self.heat:.6g} W",
            f"  stress sigma = {self.stress:.6g} Pa",
            f"  k_eff        = {self.k_eff:.6g} W/(m K)",
        ]
        n = len(self.T)
        idx = range(n) if n <= 12 else sorted(set(np.linspace(0, n - 1, 8).astype(int)))
        lines.append("  particle      T (K)      u_nd")
        for i in idx:
            lines.append(f"  {i + 1:8d} {self.T[i]:10.4f} {self.u_nd[i]:9.5f}")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def solve_cma(scene, c_sigma: str | float | None = None, conductivity: str | None = None) -> CmaResult:
    """The continuum (CMA) answer for a one-material scene, in closed form.

    ``c_sigma``: 'paper' (0.306, the default via ``scene.cma_options``),
    'derived' (1/6) or a number > 0. ``conductivity``: 'batchelor' (default),
    'chan-tien' or 'siu-lee'. Raises InvalidScene for a mixed chain and
    ContactLost when the bar would be in tension (no load path, as for an
    open contact in the particle model).
    """
    _single_material(scene)
    c_value, c_name = resolve_c_sigma(scene.cma_options["c_sigma"] if c_sigma is None else c_sigma)
    fit = resolve_conductivity(scene.cma_options["conductivity"] if conductivity is None else conductivity)

    R = float(scene.radius[0])
    E, nu, k, alpha = (float(getattr(scene, f)[0]) for f in ("E", "nu", "k", "alpha"))
    C_n = float(normal_modulus(E, nu))
    L0, eps, dT = scene.L0, scene.strain, scene.dT
    t_mean = 0.5 * (scene.t_cold + scene.t_hot)
    b = float(bracket(eps, alpha, t_mean, scene.t_ref))
    if not b > 0:
        short = -b / 0.6
        raise ContactLost(
            f"CMA: the bar is in tension, which the continuum model cannot carry: 3/5 eps + alpha (T_mean - t_ref) "
            f"= 0.6*{eps:.6g} + {alpha:.6g}*({t_mean:.6g} - {scene.t_ref:.6g}) = {b:.3g} <= 0; thermal contraction "
            f"exceeds the compaction (the strain falls short by {short:.3g}; contact needs strain > {eps + short:.6g})",
            shortfall=short, contact=None, model="cma")
    sigma = c_value * C_n * b**1.5
    area = (2 * R) ** 2
    k_t = float(effective_conductivity(sigma, k, C_n, CONDUCTIVITY[fit]))
    L = (1 - eps) * L0
    X = reference_centres(np.asarray(scene.radius, dtype=float))
    u = displacement(X, eps, alpha, dT, L0)
    warnings = []
    if scene.h_cold == scene.h_hot:
        finite = [] if math.isinf(scene.h_cold) else [f"h_wall = {scene.h_cold:.3g}"]
    else:
        finite = [f"{name} = {h:.3g}" for name, h in (("h_cold", scene.h_cold), ("h_hot", scene.h_hot))
                  if not math.isinf(h)]
    if finite:
        warnings.append(f"{' and '.join(finite)} W/(m^2 K) ignored: the continuum model has no wall resistance "
                        "and holds the ends of the bar at the wall temperatures")
    return CmaResult(scene=scene, force=sigma * area, heat=k_t * area * dT / L, stress=sigma, k_eff=k_t,
                     c_sigma=c_value, c_sigma_name=c_name, conductivity=fit, bracket=b, X=X,
                     T=temperature(X, scene.t_cold, scene.t_hot, L0), u=u, u_nd=nondimensional(u), x=X - u,
                     warnings=warnings)
