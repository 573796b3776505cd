"""Solvers of the paper's depth-averaged equations.

* :func:`simulate`: the Saint-Venant equations (2)-(3) in 1D or 2D (finite volumes,
  MUSCL-Hancock with Roe/HLL fluxes, compiled, or MUSCL + HLL + SSP-RK2; friction by
  projection) -> xarray Dataset;
* :func:`avalanche_on_layer`: an avalanche released on a static layer (a ready-made
  :func:`simulate` call);
* :func:`simulate_reduced`: the reduced equation (4), ``h_t + a(h) h_x = nu h_xx``;
* :mod:`exact`: the Ritter, Stoker and Mangeney dam-break solutions.
"""

from __future__ import annotations

from granimg.solver import exact
from granimg.solver.reduced import simulate_reduced
from granimg.solver.run import (
    avalanche_on_layer,
    front_positions,
    gray_edwards_viscosity,
    profile_factor,
    simulate,
)

#: 1D and 2D runs share one entry point: give ``y`` for a 2-D run.
simulate_2d = simulate

__all__ = [
    "avalanche_on_layer",
    "exact",
    "front_positions",
    "gray_edwards_viscosity",
    "profile_factor",
    "simulate",
    "simulate_2d",
    "simulate_reduced",
]
