"""``granimg demo``: the main job on the embedded default.

Renders a synthetic sand avalanche and a synthetic glass-bead avalanche with the
generator of the top-level ``synthetic`` package (exact ground truth), writes them as
ordinary footage files with an ``experiment.toml`` that holds only what an experimenter
would know, analyses them exactly as ``granimg analyze`` would, and prints what was
measured beside the truth.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pandas as pd

__all__ = ["QUANTITIES", "case_files", "compare", "run_demo"]

QUANTITIES = ["u_f", "u_p", "u_p_over_u_f", "h_s", "h_m", "h_m_over_h_s", "Fr_f", "Fr_p",
              "area_max", "length_max", "width_max"]
_UNITS = {"u_f": "m/s", "u_p": "m/s", "h_s": "mm", "h_m": "mm", "area_max": "cm2",
          "length_max": "cm", "width_max": "cm"}
_SIZES = ("area_max", "length_max", "width_max")
_SCALE = {"h_s": 1e3, "h_m": 1e3, "area_max": 1e4, "length_max": 1e2, "width_max": 1e2}


def case_files(case_dir: str | Path) -> dict[str, Path]:
    """The footage files of a written synthetic case: frames, laser, reference, experiment.

    ``synthetic.write_case`` names them ``frames``, ``laser`` and ``reference`` with the
    format's extension (or as folders of numbered images).
    """
    case_dir = Path(case_dir)
    found: dict[str, Path] = {"experiment": case_dir / "experiment.toml"}
    for key in ("frames", "laser", "reference"):
        hits = sorted(p for p in case_dir.glob(f"{key}*") if p.suffix not in (".json", ".nc", ".toml"))
        if hits:
            found[key] = hits[0]
    if "frames" not in found or not found["experiment"].exists():
        from granimg.errors import FootageError

        raise FootageError(f"{case_dir}: not a synthetic case (no frames.* or experiment.toml)")
    return found


def _truth_regime(truth: dict) -> str:
    if "regime" in truth:
        return str(truth["regime"])
    return "shock" if truth["u_p"] > truth["u_f"] else "continuous"


def compare(table: pd.DataFrame, truth: dict, *, material: str) -> pd.DataFrame:
    """Measured (first avalanche) beside truth: one row a quantity, with the error in %."""
    row = table.iloc[0] if len(table) else None
    out = []
    def add(name: str, q: str, t) -> None:
        m = float(row[q]) if row is not None and q in row and pd.notna(row[q]) else math.nan
        err = 100.0 * (m - t) / t if t not in (None, 0) and math.isfinite(m) else math.nan
        out.append({"material": material, "quantity": name, "measured": m,
                    "truth": math.nan if t is None else float(t), "error_pct": err})

    for q in QUANTITIES:
        add(q, q, truth.get(q))
    # sizes against both of the generator's truths: its footprint (above, where the
    # surface stands >= 10 % of the avalanche's height over the static layer) and the
    # region where grains move at all, creeping tail included
    for q in _SIZES:
        if truth.get(q.replace("_max", "_moving_max")) is not None:
            add(f"{q} (moving)", q, truth[q.replace("_max", "_moving_max")])
    regime_m = str(row["regime_observed"]) if row is not None else "none"
    out.append({"material": material, "quantity": "regime_observed", "measured": regime_m,
                "truth": _truth_regime(truth), "error_pct": math.nan})
    if row is not None:
        out.append({"material": material, "quantity": "regime_predicted",
                    "measured": str(row["regime_predicted"]), "truth": _truth_regime(truth),
                    "error_pct": math.nan})
    return pd.DataFrame(out)


def _fmt(q: str, v) -> str:
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            return v
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v * _SCALE.get(q.split()[0], 1.0):.4g}"


def run_demo(out: str | Path = "granimg-demo", *, quiet: bool = False, seed: int = 2005) -> pd.DataFrame:
    """Render, analyse and compare a sand and a glass-bead avalanche.

    Parameters
    ----------
    out : path
        Folder for the footage, the results and ``comparison.csv``; an earlier demo's
        output there is replaced, any other non-empty folder is refused.
    quiet : bool
        Print nothing.
    seed : int
        Seed of the renders.

    Returns
    -------
    DataFrame
        One row per material and quantity: measured, truth, error [%].
    """
    import synthetic
    from granimg.campaign import analyze_file
    from granimg.output import atomic_path

    out = _fresh(Path(out))
    parts = []
    for preset, material in (("sand", "sand"), ("beads", "glass beads")):
        t0 = time.perf_counter()
        case = synthetic.make_case(preset, seed=seed, noise="realistic")
        case_dir = Path(synthetic.write_case(case, out / preset / "footage", format="tiff"))
        files = case_files(case_dir)
        tab = analyze_file(files["frames"], files["experiment"], out / preset / "results",
                           laser=files.get("laser"), reference=files.get("reference"))
        parts.append(compare(tab, case.truth, material=material))
        if not quiet:
            print(f"{material}: rendered and analysed in {time.perf_counter() - t0:.1f} s "
                  f"-> {out / preset / 'results'}")
    table = pd.concat(parts, ignore_index=True)
    (out / _MARKER).write_text("written by granimg demo; rerunning the demo replaces this folder\n")
    with atomic_path(out / "comparison.csv") as tmp:
        table.to_csv(tmp, index=False, float_format="%.6g")
    if not quiet:
        print()
        print(_side_by_side(table))
        print(f"\nfootage, results and figures in {out}/; comparison in {out / 'comparison.csv'}")
    return table


_MARKER = ".granimg-demo"
"""File that marks a folder as a finished demo's output (which a rerun may replace)."""


def _fresh(out: Path) -> Path:
    """`out`, emptied if it holds an earlier demo's output; an error if it holds anything else."""
    import shutil

    from granimg.errors import GranimgError

    if out.exists() and any(out.iterdir()):
        if not (out / _MARKER).is_file():
            raise GranimgError(f"{out}: exists, is not empty and is not an earlier demo's "
                               "output; choose another folder with --out")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _side_by_side(table: pd.DataFrame) -> str:
    mats = list(dict.fromkeys(table["material"]))
    w_q, w_m, w_t, w_e = 18, 13, 12, 9
    head1 = f"{'':<{w_q + 8}}" + "".join(f"  {m:^{w_m + w_t + w_e}}" for m in mats)
    head2 = f"{'quantity':<{w_q + 8}}" + "".join(
        f"  {'measured':>{w_m}}{'truth':>{w_t}}{'error':>{w_e}}" for _ in mats)
    lines = [head1, head2, "-" * len(head2)]
    for q in dict.fromkeys(table["quantity"]):
        unit = _UNITS.get(q.split()[0], "")
        label = q if not unit else (f"{q.split()[0]} [{unit}]" + q[len(q.split()[0]):])
        line = f"{label:<{w_q + 8}}"
        for m in mats:
            r = table[(table["material"] == m) & (table["quantity"] == q)]
            if not len(r):
                line += " " * (2 + w_m + w_t + w_e)
                continue
            r = r.iloc[0]
            e = r["error_pct"]
            es = f"{e:+.1f}%" if isinstance(e, float) and math.isfinite(e) else ""
            line += f"  {_fmt(q, r['measured']):>{w_m}}{_fmt(q, r['truth']):>{w_t}}{es:>{w_e}}"
        lines.append(line)
    lines.append("(sizes: truth is the footprint, where the surface stands >= 10 % of the "
                 "avalanche's height\n above the static layer; (moving): the region where "
                 "grains move at all, whose slowest, creeping\n tail image differencing misses "
                 "under noise; see docs/methods.md)")
    return "\n".join(lines)
