"""The ``granimg`` command: argparse onto the public functions, no logic of its own."""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from granimg.errors import GranimgError

FORMATS = ("tiff", "tiff-seq", "png-seq", "avi", "cine")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="granimg",
        description="High-speed footage of granular avalanches to physical measurements.",
    )
    p.add_argument("--version", action="version", version=f"granimg {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("info", help="what a loader sees in a footage file")
    s.add_argument("footage", type=Path)
    s.add_argument("--json", action="store_true", help="print JSON")

    s = sub.add_parser("analyze", help="analyse one video: tables, results.nc, figures")
    s.add_argument("footage", type=Path)
    s.add_argument("--experiment", "-e", type=Path, required=True, help="experiment.toml")
    s.add_argument("--laser", type=Path, help="laser-sheet footage")
    s.add_argument("--reference", type=Path, help="bare-plane laser reference footage")
    s.add_argument("--out", "-o", type=Path, required=True, help="output folder")
    s.add_argument("--method", choices=("radon", "hough"), default="radon")
    s.add_argument("--no-figures", action="store_true")
    s.add_argument("--quiet", "-q", action="store_true")

    s = sub.add_parser("batch", help="a campaign of videos on dask.distributed (resumable)")
    s.add_argument("campaign", type=Path, help="campaign.toml")
    s.add_argument("--out", "-o", type=Path, required=True)
    s.add_argument("--scheduler", help="address of a running dask scheduler (default: LocalCluster)")
    s.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes")
    s.add_argument("--method", choices=("radon", "hough"), default="radon")
    s.add_argument("--no-figures", action="store_true", help="no per-video figures")
    s.add_argument("--quiet", "-q", action="store_true")

    s = sub.add_parser("synth", help="render a synthetic avalanche with exact truth")
    s.add_argument("preset", help="sand or beads")
    s.add_argument("--out", "-o", type=Path, required=True)
    s.add_argument("--format", choices=FORMATS, default="tiff")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--frames", type=int, help="number of frames")
    s.add_argument("--fps", type=float)
    s.add_argument("--noise", choices=("clean", "realistic", "heavy"), default="realistic")
    s.add_argument("--downslope", choices=("+x", "-x", "+y", "-y"), default="+x")
    s.add_argument("--avalanches", type=int, default=1)
    s.add_argument("--flicker", action="store_true", help="global illumination flicker")
    s.add_argument("--shake", action="store_true", help="camera shake (sub-pixel jitter)")

    s = sub.add_parser("demo", help="the main job on the embedded default: synthetic sand and "
                       "beads avalanches analysed beside their truth")
    s.add_argument("--out", "-o", type=Path, default=Path("granimg-demo"))
    s.add_argument("--quiet", "-q", action="store_true")

    s = sub.add_parser("theory", help="the paper's depth-averaged theory for a material")
    s.add_argument("--material", default="sand")
    s.add_argument("--theta", type=float, required=True, help="incline angle [deg]")
    s.add_argument("--alpha", type=float, default=4.0 / 3.0)
    s.add_argument("--K", type=float, default=1.0)

    s = sub.add_parser("simulate", help="run the Saint-Venant solver: an avalanche on a static layer")
    s.add_argument("--material", default="sand")
    s.add_argument("--theta", type=float, required=True, help="incline angle [deg]")
    s.add_argument("--h-s", type=float, required=True, help="static layer thickness [m]")
    s.add_argument("--hump", type=float, default=1.5,
                   help="initial hump height above the static layer, in units of h_s")
    s.add_argument("--length", type=float, default=0.5, help="plane length [m]")
    s.add_argument("--dx", type=float, default=1e-3, help="cell size [m]")
    s.add_argument("--t-end", type=float, default=1.0, help="duration [s]")
    s.add_argument("--out", "-o", type=Path, required=True, help="output .nc file")
    s.add_argument("--quiet", "-q", action="store_true")
    return p


def _version() -> str:
    from granimg import __version__

    return __version__


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``granimg`` command; returns the exit status."""
    args = _parser().parse_args(argv)
    shown = warnings.showwarning
    warnings.showwarning = _warning_line if not getattr(args, "quiet", False) else _no_warning
    try:
        status = int(_COMMANDS[args.command](args) or 0)
        sys.stdout.flush()  # a closed pipe is found here, not in the interpreter's exit
        return status
    except GranimgError as exc:
        print(f"granimg: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("granimg: interrupted; finished outputs are kept, rerun to resume", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `granimg theory ... | head`: the reader left; not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that the exit's flush does not raise again
        return 141
    finally:
        warnings.showwarning = shown


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as one line (granimg's own name the file and the problem), no source line."""
    from granimg.errors import FootageWarning

    kind = "" if issubclass(category, FootageWarning) else f"{category.__name__}: "
    print(f"granimg: warning: {kind}{message}", file=sys.stderr if file is None else file)


def _no_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """--quiet: errors only (an analysis keeps its warnings in summary.json)."""


def _info(args) -> int:
    from granimg.io import describe

    d = describe(args.footage)
    if args.json:
        print(json.dumps(d, indent=1, default=str))
    else:
        width = max(map(len, d))
        for k, v in d.items():
            if isinstance(v, dict):
                print(f"{k:<{width}}")
                for kk, vv in v.items():
                    print(f"  {kk}: {vv}")
            else:
                print(f"{k:<{width}}  {v}")
    return 0


def _interactive(stream) -> bool:
    """Whether `stream` is a terminal: progress bars are for people watching, not for a
    log file or a pipe (where each redraw would be another line)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or closed
        return False


def _analyze(args) -> int:
    from granimg.campaign import analyze_file

    tab = analyze_file(args.footage, args.experiment, args.out, laser=args.laser,
                       reference=args.reference, method=args.method, figures=not args.no_figures,
                       progress=not args.quiet and _interactive(sys.stderr))
    if not args.quiet:
        from granimg.output import read_summary

        print(_format_table(tab))
        summary = read_summary(args.out) or {}
        footage = summary.get("footage", {})
        if footage.get("steadied"):
            print(f"camera shake {footage['shake_rms_px']:.2f} px rms: frames steadied before differencing")
        if summary.get("sizes_lower_bound"):
            ids = ", ".join(str(i) for i in summary["sizes_lower_bound"])
            print(f"avalanche {ids}: largest at the clip's first or last frames, so its sizes "
                  "are lower bounds")
        print(f"results in {args.out}/ (avalanches.csv, results.nc, summary.json)")
    return 0


def _batch(args) -> int:
    from granimg.campaign import read_campaign, run_campaign

    videos = read_campaign(args.campaign)
    res = run_campaign(videos, args.out, scheduler=args.scheduler, n_workers=args.workers,
                       method=args.method, figures=not args.no_figures, progress=not args.quiet)
    if not args.quiet:
        print(f"{len(res.ran)} analysed, {len(res.skipped)} already done, {len(res.failures)} failed; "
              f"{len(res.table)} avalanches in {args.out / 'campaign.csv'}")
        for f in res.failures:
            print(f"  failed: {f['name']}: {f['error']}")
    return 1 if res.failures else 0


def _synth(args) -> int:
    import synthetic

    options = {"noise": args.noise, "downslope": args.downslope, "n_avalanches": args.avalanches,
               "flicker": args.flicker, "jitter": args.shake}
    if args.frames:
        options["n_frames"] = args.frames
    if args.fps:
        options["fps"] = args.fps
    case = synthetic.make_case(args.preset, seed=args.seed, **options)
    out = synthetic.write_case(case, args.out, format=args.format)
    print(f"wrote {out}")
    return 0


def _demo(args) -> int:
    from granimg.demo import run_demo

    run_demo(args.out, quiet=args.quiet)
    return 0


def _theory(args) -> int:
    from granimg import theory

    rheology = _preset(args.material)
    print(theory.report(rheology, theta_deg=args.theta, alpha=args.alpha, K=args.K))
    return 0


def _simulate(args) -> int:
    from granimg.output import atomic_path
    from granimg.solver import avalanche_on_layer

    ds = avalanche_on_layer(_preset(args.material), theta_deg=args.theta, h_s=args.h_s,
                            hump_height=args.hump * args.h_s, length=args.length, dx=args.dx,
                            t_end=args.t_end, progress=not args.quiet)
    with atomic_path(args.out) as tmp:
        ds.to_netcdf(tmp, engine="scipy")
    print(f"wrote {args.out}")
    return 0


def _preset(material: str):
    """The rheology preset `material`; an unknown name is the user's error, in one line."""
    from granimg.errors import ExperimentError
    from granimg.theory import Rheology

    try:
        return Rheology.preset(material)
    except KeyError as exc:
        raise ExperimentError(f"--material {material!r}: {exc.args[0]}") from None


def _format_table(tab) -> str:
    if not len(tab):
        return "no avalanche found"
    cols = ["avalanche_id", "u_f", "u_p", "u_p_over_u_f", "h_s", "h_m", "Fr_f", "Fr_p",
            "area_max", "regime_observed", "regime_predicted"]
    return tab[[c for c in cols if c in tab]].to_string(index=False, float_format=lambda v: f"{v:.4g}")


_COMMANDS = {
    "info": _info,
    "analyze": _analyze,
    "batch": _batch,
    "synth": _synth,
    "demo": _demo,
    "theory": _theory,
    "simulate": _simulate,
}


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
