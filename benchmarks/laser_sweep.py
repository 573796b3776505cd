"""Randomized robustness sweep of the laser stage on tests/altlaser.py.

    python benchmarks/laser_sweep.py --n 200 --out cases.jsonl       # cases 0..199
    python benchmarks/laser_sweep.py --n 100 --start 1 --step 2 ...  # the odd ids
    python benchmarks/laser_sweep.py --ids 17 42 --out again.jsonl    # re-run cases by id
    python benchmarks/laser_sweep.py --summary a.jsonl[,b.jsonl]      # summarise logs

Each case is drawn from its id alone (:func:`altlaser.case`): the scene (phi 10-45 deg,
h_s 5-30 px of shift, a rise of 0.5-2 h_s, the sheet's side, front speed, size) and a
random look (line profile and width, saturation, speckle, noise, bit depth, shadows,
tilt...); one case in five is clean (no speckle, noise, texture, shadows, saturation).
Three cases in four have a bare-plane reference; the others are given h_s (only h_m is
measured). One JSON line per case: params, truth, measured, errors: the line-centre RMS
[px] where both the stage and the truth have a centre, the share of the columns lost
where the line is there (``lost``), the share of the columns given a centre where the
line is shadowed (``filled``: gaps must be marked, not filled), h_s and h_m relative
errors, the sign, and whether the stage raised. The issue's bounds (#6): centre RMS
<= 0.1 px clean, <= 0.3 px with speckle and noise; h_s, h_m within 3 %. Not a test: it
prints and logs, for the notes.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
import altlaser

from granimg import laser
from granimg.calibration import LaserSetup


def run_case(cid: int) -> dict:
    t0 = time.perf_counter()
    frames, ref, tr, p = altlaser.case(cid)
    out: dict = {"params": p, "truth": {"h_s": tr["h_s"], "h_m": tr["h_m"], "sign": tr["sign"]}}
    mpp = p["scene"]["m_per_px"]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if p["scene"]["with_reference"]:
                res = laser.measure(frames, LaserSetup(phi_deg=p["scene"]["phi_deg"]), reference=ref)
            else:
                res = laser.measure(frames, LaserSetup(phi_deg=p["scene"]["phi_deg"], h_s=tr["h_s"]))
        pos = res.x_line.values / mpp
        there = np.isfinite(tr["x_line"])
        both = there & np.isfinite(pos)
        err = pos - tr["x_line"]
        out.update(
            rms_px=float(np.sqrt(np.mean(err[both] ** 2))) if both.any() else math.nan,
            p99_px=float(np.percentile(np.abs(err[both]), 99)) if both.any() else math.nan,
            bias_px=float(np.mean(err[both])) if both.any() else math.nan,
            lost=float(1 - both.sum() / max(there.sum(), 1)),
            filled=float(np.isfinite(pos[~there]).mean()) if (~there).any() else 0.0,
            h_s=float(res.h_s), h_m=float(res.h_m), sign=int(res.attrs["shift_sign"]),
            e_h_s=float(res.h_s) / tr["h_s"] - 1 if p["scene"]["with_reference"] else math.nan,
            e_h_m=float(res.h_m) / tr["h_m"] - 1,
            sigma_px=float(res.attrs["line_sigma_px"]),
        )
    except Exception as exc:  # noqa: BLE001
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["tb"] = traceback.format_exc()[-2000:]
    out["seconds"] = time.perf_counter() - t0
    out["fail"] = classify(out)
    return out


def classify(o: dict) -> list[str]:
    if "error" in o:
        return ["exception"]
    f = []
    tol = 0.1 if o["params"]["clean"] else 0.3
    if not o["rms_px"] <= tol:
        f.append("centre")
    if o["lost"] > 0.02:
        f.append("lost")
    if o["filled"] > 0.02:
        f.append("filled")
    if np.isfinite(o["e_h_s"]) and abs(o["e_h_s"]) > 0.03:
        f.append("h_s")
    if not abs(o["e_h_m"]) <= 0.03:
        f.append("h_m")
    if o["sign"] != o["truth"]["sign"]:
        f.append("sign")
    return f


def _group(rows, key):
    out = {}
    for o in rows:
        out.setdefault(key(o), []).append(o)
    return out


def summary(rows: list[dict]) -> str:
    lines = []
    ok = [o for o in rows if "error" not in o]

    def stats(sub, name):
        if not sub:
            return f"{name:22s} n=0"
        r = np.array([o["rms_px"] for o in sub])
        hs = np.abs([o["e_h_s"] for o in sub if np.isfinite(o["e_h_s"])])
        hm = np.abs([o["e_h_m"] for o in sub])
        lost = np.array([o["lost"] for o in sub])
        nf = sum(1 for o in sub if o["fail"])
        q = lambda a, p: float(np.nanpercentile(a, p)) if len(a) else math.nan
        return (f"{name:22s} n={len(sub):3d} fail={nf:3d}  rms med {q(r, 50):.3f} p90 {q(r, 90):.3f} px"
                f"  |h_s| med {100*q(hs, 50):.2f} p90 {100*q(hs, 90):.2f} %"
                f"  |h_m| med {100*q(hm, 50):.2f} p90 {100*q(hm, 90):.2f} %"
                f"  lost med {100*q(lost, 50):.1f} p90 {100*q(lost, 90):.1f} %")

    lines.append(stats(ok, "all"))
    n_err = len(rows) - len(ok)
    lines.append(f"raised: {n_err}" + "".join(f"\n  {o['params']['id']}: {o['error']}" for o in rows if "error" in o))
    fails = {}
    for o in rows:
        for f in o["fail"]:
            fails.setdefault(f, []).append(o["params"]["id"])
    for f, ids in sorted(fails.items()):
        lines.append(f"fail {f:10s} {len(ids):3d}: {ids}")
    groups = [
        ("clean", lambda o: "clean" if o["params"]["clean"] else "noisy"),
        ("profile", lambda o: o["params"]["look"]["profile"]),
        ("saturated", lambda o: "saturated" if o["params"]["look"]["peak"] > 1 else "unsaturated"),
        ("bits", lambda o: f"{o['params']['look']['bits']} bit"),
        ("width", lambda o: f"width {int(o['params']['look']['width_px'] // 2) * 2}-{int(o['params']['look']['width_px'] // 2) * 2 + 2} px"),
        ("speckle", lambda o: f"speckle {o['params']['look']['speckle']:.1f}"[:12]),
        ("reference", lambda o: "reference" if o["params"]["scene"]["with_reference"] else "given h_s"),
        ("shadows", lambda o: f"shadows {o['params']['look']['shadows']}"),
    ]
    for title, key in groups:
        lines.append(f"-- by {title}")
        for k, sub in sorted(_group(ok, key).items()):
            lines.append("  " + stats(sub, str(k)))
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--step", type=int, default=1)
    ap.add_argument("--out", default="laser_sweep.jsonl")
    ap.add_argument("--ids", type=int, nargs="*")
    ap.add_argument("--summary", help="comma-separated logs to summarise (no run)")
    args = ap.parse_args()
    if args.summary:
        rows = [json.loads(s) for f in args.summary.split(",") for s in open(f) if s.strip()]
        print(summary(rows))
        return
    ids = args.ids if args.ids else range(args.start, args.start + args.n * args.step, args.step)
    rows = []
    with open(args.out, "a") as fh:
        for cid in ids:
            o = run_case(cid)
            rows.append(o)
            fh.write(json.dumps(o, default=float) + "\n")
            fh.flush()
            lk = o["params"]["look"]
            print(f"{cid:5d} {lk['profile']:6s} w={lk['width_px']:.1f} pk={lk['peak']:.2f} "
                  f"sp={lk['speckle']:.2f} {lk['bits']:2d}b rms={o.get('rms_px', math.nan):.3f} "
                  f"lost={100*o.get('lost', math.nan):.1f}% hs={100*o.get('e_h_s', math.nan):+.2f}% "
                  f"hm={100*o.get('e_h_m', math.nan):+.2f}% {o['seconds']:.1f}s {o['fail']}",
                  flush=True)
    print(summary(rows))


if __name__ == "__main__":
    main()
