"""Benchmark of granimg.solver against clawpack's PyClaw, and of the 2-D solver.

1. Wet dam break h = 3 | 1 on [-5, 5] m, g = 1, t = 2 (Stoker's exact solution), N = 500 ..
   16000 cells, side by side with PyClaw (classic Lax-Wendroff-LeVeque, Roe solver with
   entropy fix, MC limiter, Fortran kernels, CFL 0.9) in the same run: wall time, steps,
   cell-steps per second, and the L1 error of h against the exact solution.  granimg's
   default step is MUSCL-Hancock (one flux evaluation, Roe/HLL, compiled by numba) at CFL
   0.9, as many steps as PyClaw; its numpy SSP-RK2 scheme (two flux evaluations at CFL
   0.45) is shown beside it.  The compiled kernels are built (or loaded from numba's
   on-disk cache) before the clock starts; that one-off time is printed.
2. granimg's 2-D solver on 512 x 128 cells (a frictionless column collapse): cell-steps/s.
3. Wall time of a 2 s sand avalanche on a 0.5 m x 0.1 m plane at 1 mm cells.

PyClaw is benchmark-only (``apt-get install gfortran; pip install clawpack``); without it
the comparison falls back to granimg's own first-order scheme (limiter "none") as baseline.
Figures are medians of repeats; machine noise is large (2 shared cores).

Run: ``python benchmarks/solver.py [--quick]``
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np

from granimg.solver import avalanche_on_layer, exact, simulate
from granimg.theory import Rheology

LO, HI, T_END, G = -5.0, 5.0, 2.0, 1.0


def _cells(n):
    dx = (HI - LO) / n
    return LO + (np.arange(n) + 0.5) * dx, dx


def _l1(h, x, dx):
    ref = exact.stoker(x, T_END, h_left=3.0, h_right=1.0, g=G).h.values
    return float(np.abs(h - ref).sum() * dx)


def run_granimg(n, limiter="mc", scheme="hancock"):
    x, dx = _cells(n)
    t0 = time.perf_counter()
    ds = simulate(
        np.where(x < 0, 3.0, 1.0),
        x=x,
        theta_deg=0.0,
        alpha=1.0,
        g=G,
        t_end=T_END,
        n_out=2,
        limiter=limiter,
        scheme=scheme,
    )
    wall = time.perf_counter() - t0
    return wall, ds.attrs["n_steps"], _l1(ds.h.values[-1], x, dx)


def _pyclaw_dam_break(n: int, h_left: float, h_right: float):
    """PyClaw (Roe with entropy fix, MC limiter, Fortran) run on the dam break
    ``h_left | h_right`` over [LO, HI] to T_END: (final q, cell centres, wall [s], steps)."""
    from clawpack import pyclaw, riemann

    solver = pyclaw.ClawSolver1D(riemann.shallow_roe_with_efix_1D)
    solver.limiters = pyclaw.limiters.tvd.MC
    solver.kernel_language = "Fortran"
    solver.bc_lower[0] = pyclaw.BC.extrap
    solver.bc_upper[0] = pyclaw.BC.extrap
    domain = pyclaw.Domain(pyclaw.Dimension(LO, HI, n, name="x"))
    state = pyclaw.State(domain, 2)
    state.problem_data["grav"] = G
    xc = state.grid.x.centers
    state.q[0, :] = np.where(xc < 0, h_left, h_right)
    state.q[1, :] = 0.0
    claw = pyclaw.Controller()
    claw.tfinal = T_END
    claw.num_output_times = 1
    claw.solution = pyclaw.Solution(state, domain)
    claw.solver = solver
    claw.output_format = None
    claw.keep_copy = True
    claw.verbosity = 0
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):  # the dry bed makes Roe's speeds NaN
        claw.run()
    return claw.frames[-1].q, xc, time.perf_counter() - t0, solver.status["numsteps"]


def run_pyclaw(n):
    q, xc, wall, steps = _pyclaw_dam_break(n, 3.0, 1.0)
    return wall, steps, _l1(q[0], xc, (HI - LO) / n)


def dry_dam_break(n: int = 500) -> str:
    """Ritter's dry dam break 1 | 0 (exactly zero depth): granimg's L1 error, PyClaw's NaNs."""
    x, dx = _cells(n)
    ds = simulate(
        np.where(x < 0, 1.0, 0.0), x=x, theta_deg=0.0, alpha=1.0, g=G, t_end=T_END, n_out=2
    )
    ref = exact.ritter(x, T_END, h0=1.0, g=G).h.values
    out = f"  granimg: L1 = {np.abs(ds.h.values[-1] - ref).sum() * dx:.2e}, finite: {bool(np.isfinite(ds.h).all())}"
    try:
        import clawpack  # noqa: F401
    except ImportError:
        return out + "; pyclaw not installed"
    q, _, _, _ = _pyclaw_dam_break(n, 1.0, 0.0)
    return out + f"; pyclaw: {int(np.isnan(q).sum())} NaN values of {q.size}"


def median_run(fn, n, repeats):
    runs = [fn(n) for _ in range(repeats)]
    wall = statistics.median(r[0] for r in runs)
    return wall, runs[0][1], runs[0][2]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer sizes and repeats")
    args = ap.parse_args()
    sizes = [500, 2000, 4000] if args.quick else [500, 1000, 2000, 4000, 8000, 16000]
    try:
        import clawpack  # noqa: F401

        base_name, base = "pyclaw", run_pyclaw
    except ImportError:
        base_name, base = "granimg first order", lambda n: run_granimg(n, limiter="none")
    import numba

    print(
        f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}, "
        f"numpy {np.__version__}, numba {numba.__version__}"
    )
    t0 = time.perf_counter()
    run_granimg(50)
    print(f"compiled kernels built or loaded in {time.perf_counter() - t0:.2f} s (once per process)")
    print(f"\n1. wet dam break 3|1, g = 1, t = 2: granimg (MUSCL-Hancock, Roe/HLL) vs {base_name}")
    print(
        f"{'N':>6} | {'granimg s':>9} {'steps':>6} {'Mcs/s':>6} {'L1':>9} | "
        f"{base_name[:9]:>9} {'steps':>6} {'Mcs/s':>6} {'L1':>9} | {'time ratio':>10} {'L1 ratio':>8}"
    )
    for n in sizes:
        rep = 5 if n <= 2000 else 3 if n <= 4000 else 1
        if args.quick:
            rep = min(rep, 3)
        w1, s1, e1 = median_run(run_granimg, n, rep)
        w2, s2, e2 = median_run(base, n, rep)
        print(
            f"{n:>6} | {w1:9.3f} {s1:6d} {n * s1 / w1 / 1e6:6.2f} {e1:9.2e} | "
            f"{w2:9.3f} {s2:6d} {n * s2 / w2 / 1e6:6.2f} {e2:9.2e} | {w1 / w2:10.2f} {e1 / e2:8.2f}"
        )
    print(
        "  time ratio = granimg wall / baseline wall for the whole run (< 1: granimg faster);"
        " Mcs/s = million cell-steps per second"
    )
    print("\n1a. the same with granimg's numpy SSP-RK2 scheme (scheme='ssp-rk2', CFL 0.45)")
    for n in sizes[:3]:
        w1, s1, e1 = median_run(lambda n: run_granimg(n, scheme="ssp-rk2"), n, 3)
        print(f"{n:>6} | {w1:9.3f} {s1:6d} {n * s1 / w1 / 1e6:6.2f} {e1:9.2e}")

    print(f"\n1b. dry dam break 1 | 0 (exactly zero depth), N = 500, t = 2:\n{dry_dam_break()}")

    print("\n2. 2-D solver, 512 x 128 cells, frictionless column collapse, 0.05 s")
    x = (np.arange(512) + 0.5) * 1e-3
    y = (np.arange(128) + 0.5) * 1e-3
    X, Y = np.meshgrid(x, y)
    h0 = np.where((X - 0.1) ** 2 + (Y - 0.064) ** 2 < 0.03**2, 5e-3, 1e-3)
    walls = []
    for _ in range(1 if args.quick else 3):
        t0 = time.perf_counter()
        ds = simulate(
            h0,
            x=x,
            y=y,
            theta_deg=0.0,
            alpha=1.0,
            t_end=0.05,
            n_out=2,
            boundary="wall",
            boundary_y="wall",
        )
        walls.append(time.perf_counter() - t0)
    w = statistics.median(walls)
    ns = ds.attrs["n_steps"]
    print(f"  {ns} steps in {w:.2f} s: {512 * 128 * ns / w / 1e6:.2f} M cell-steps/s")

    print("\n3. 2 s sand avalanche on a 0.5 m x 0.1 m plane, 1 mm cells (500 x 100), theta = 36.8")
    t0 = time.perf_counter()
    ds = avalanche_on_layer(
        Rheology.preset("sand"),
        theta_deg=36.8,
        h_s=1.5e-3,
        hump_height=3e-3,
        hump_length=0.05,
        length=0.5,
        dx=1e-3,
        width=0.1,
        hump_width=0.05,
        t_end=2.0,
        n_out=21,
    )
    w = time.perf_counter() - t0
    ns = ds.attrs["n_steps"]
    print(
        f"  {ns} steps in {w:.1f} s ({500 * 100 * ns / w / 1e6:.2f} M cell-steps/s); "
        f"front at {float(ds.x_front.isel(t=-1)):.3f} m"
    )


if __name__ == "__main__":
    main()
