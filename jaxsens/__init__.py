"""jaxsens: sensitivity-aware trajectory optimization (PRONTO) in JAX."""

from ._adjoint import (
    AbstractAdjoint as AbstractAdjoint,
    ImplicitAdjoint as ImplicitAdjoint,
    UnrolledAdjoint as UnrolledAdjoint,
)
from ._bfgs import BFGS as BFGS
from ._continuous_descent import ContinuousFirstOrder as ContinuousFirstOrder
from ._cost import AbstractCost as AbstractCost, QuadraticCost as QuadraticCost
from ._descent import (
    AbstractDescent as AbstractDescent,
    Direction as Direction,
    FirstOrder as FirstOrder,
    Iterate as Iterate,
)
from ._diagnostics import DescentProfile as DescentProfile, descent_profile as descent_profile
from ._integrate import RK4 as RK4
from ._jit import compiler_options as compiler_options
from ._lagrangian import lagrangian_dynamics as lagrangian_dynamics
from ._problem import Problem as Problem
from ._newton import Newton as Newton
from ._pronto import pronto as pronto
from ._regulator import Regulator as Regulator
from ._scalarize import scalarize as scalarize
from ._search import AbstractSearch as AbstractSearch, Armijo as Armijo, SearchResult as SearchResult
from ._sensitivity import (
    SensitivityCost as SensitivityCost,
    augment_sensitivity as augment_sensitivity,
    nominal as nominal,
    with_sensitivity as with_sensitivity,
)
from ._simulate import l2_error as l2_error, rollout as rollout
from ._solution import RESULTS as RESULTS, Solution as Solution, Stats as Stats
from ._sweep import sweep as sweep
from ._trajectory import Trajectory as Trajectory
from ._tvlqr import tvlqr as tvlqr

__version__ = "0.1.0"
