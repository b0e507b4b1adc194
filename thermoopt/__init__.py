"""thermoopt: steady thermo-mechanical equilibrium of confined chains of Hertzian spheres."""
from . import contacts, registry
from .errors import (ContactLost, ConvergenceError, InvalidData, InvalidScene, NoEquilibrium,
                     ThermooptError)
from .materials import LIBRARY, Material
from .result import ContinuationPath, Result
from .scene import Scene
from .solve import solve
from .cma import CmaResult, solve_cma
from .inverse import FitResult, fit
from .sweeps import sweep
from .verify import Status, Verdict

__version__ = "0.1.0"

__all__ = ["Scene", "solve", "Result", "ContinuationPath", "Material", "LIBRARY", "ThermooptError",
           "InvalidScene", "InvalidData", "NoEquilibrium", "ContactLost", "ConvergenceError", "Status", "Verdict", "__version__"]
