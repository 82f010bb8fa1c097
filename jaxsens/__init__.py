"""jaxsens: sensitivity-aware trajectory optimization (PRONTO) in JAX."""

import importlib.metadata as _metadata

from ._adjoint import AbstractAdjoint as AbstractAdjoint
from ._adjoint import ImplicitAdjoint as ImplicitAdjoint
from ._adjoint import UnrolledAdjoint as UnrolledAdjoint
from ._barrier import Barrier as Barrier
from ._bfgs import BFGS as BFGS
from ._constraints import AbstractConstraint as AbstractConstraint
from ._constraints import Bounds as Bounds
from ._constraints import Inequality as Inequality
from ._continuous_descent import ContinuousFirstOrder as ContinuousFirstOrder
from ._cost import AbstractCost as AbstractCost
from ._cost import QuadraticCost as QuadraticCost
from ._descent import AbstractDescent as AbstractDescent
from ._descent import Direction as Direction
from ._descent import FirstOrder as FirstOrder
from ._descent import Iterate as Iterate
from ._diagnostics import DescentProfile as DescentProfile
from ._diagnostics import descent_profile as descent_profile
from ._ensemble import ensemble as ensemble
from ._integrate import RK4 as RK4
from ._integrate import DiscreteMap as DiscreteMap
from ._jit import compiler_options as compiler_options
from ._lagrangian import lagrangian_dynamics as lagrangian_dynamics
from ._newton import Newton as Newton
from ._problem import DiscreteProblem as DiscreteProblem
from ._problem import Problem as Problem
from ._pronto import pronto as pronto
from ._redesign import Redesigned as Redesigned
from ._redesign import redesign as redesign
from ._regulator import Regulator as Regulator
from ._scalarize import scalarize as scalarize
from ._search import AbstractSearch as AbstractSearch
from ._search import Armijo as Armijo
from ._search import SearchResult as SearchResult
from ._sensitivity import SensitivityCost as SensitivityCost
from ._sensitivity import augment_sensitivity as augment_sensitivity
from ._sensitivity import nominal as nominal
from ._sensitivity import with_sensitivity as with_sensitivity
from ._simulate import l2_error as l2_error
from ._simulate import rollout as rollout
from ._solution import RESULTS as RESULTS
from ._solution import Solution as Solution
from ._solution import Stats as Stats
from ._sweep import sweep as sweep
from ._trajectory import Trajectory as Trajectory
from ._tvlqr import tvlqr as tvlqr

try:
    __version__ = _metadata.version("jaxsens")
except _metadata.PackageNotFoundError:  # run from a source tree that is not installed
    __version__ = "0.0.0+unknown"
