"""Randomized sweep of the whole analysis on the blind renderer (tests/blindgen.py).

    python benchmarks/blind_sweep.py --n 60 --out blind.jsonl           # cases 0..59
    python benchmarks/blind_sweep.py --ids 7 12 --out again.jsonl       # re-run by id
    python benchmarks/blind_sweep.py --ids 7 --ablate-each --out abl.jsonl
        # case 7 once per feature group switched off (blindgen.ABLATIONS), and with all on
    python benchmarks/blind_sweep.py --ids 7 --ablate jitter wall ...   # those groups off

Each case is drawn from its id alone (``np.random.default_rng(id)``): material, seed, a
random :class:`blindgen.Blind` (grain size, dilation and gain of the flowing layer,
footprint growth, cross-slope profile exponent, release at the top edge or inside the
view, exposure blur, rolling shutter, vignetting and light gradient, PRNU and hot pixels,
shot and read noise, 8/10/12 bit, H.264, side wall and ruler, camera shake, every
down-slope axis), field size (256-1024 px down-slope), front speed (1.5-6 px/frame),
frame rate (500-2000 fps) and scale (50-200 um/px). The raw footage goes through
``granimg.analyze(raw, cal)``; the largest avalanche is scored against the truth.

One JSON line per case: params, truth (the u > 0 sizes and the ``*_10`` sizes of
u >= 0.1 u_p), measured numbers, relative errors (``e_*`` against u > 0, ``e10_*``
against the 10 % region), the failures: exception, missed, spurious (> 1 avalanche),
u_f > 5 %, u_p > 10 % or NaN while the front is in view >= 40 frames, the side of
u_p/u_f vs 1 (regime), sizes off by > 10 % from both truths; and ``tight``: the issue
tolerances (u_f 2 %, u_p 3 %, sizes 5 % from the nearer truth). Not a test.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
import blindgen

import granimg


def draw(case_id: int) -> dict:
    g = np.random.default_rng(case_id)
    p: dict = {"id": case_id, "gen": "blindgen"}
    kind = str(g.choice(["sand", "beads"]))
    p["kind"] = kind
    p["seed"] = int(g.integers(1, 10**6))
    bit = int(g.choice([8, 8, 10, 12]))
    look = {
        "growth_w": float(g.uniform(0.0, 0.8)),
        "growth_l": float(g.uniform(0.0, 0.6)),
        "alpha": float(g.uniform(0.3, 1.5)),
        "tail": bool(g.random() < 0.85),
        "release": str(g.choice(["top", "top", "inside"])),
        "grain_px": float(g.uniform(3.0, 6.0)),
        "poly": 0.0 if kind == "beads" else float(g.uniform(0.15, 0.4)),
        "irregular": kind == "sand",
        "specular": kind == "beads",
        "body_packing": float(g.uniform(0.6, 0.85)),
        "flow_gain": float(g.choice([0.7, 0.85, 1.0, 1.15, 1.3])),
        "exposure": float(g.choice([0.0, 0.3, 0.6, 1.0])),
        "rolling": float(g.choice([0.0, 0.0, 0.2, 0.5])),
        "vignette": float(g.uniform(0.0, 0.4)),
        "gradient": float(g.uniform(0.0, 0.4)),
        "prnu": float(g.choice([0.0, 0.01, 0.02])),
        "hot": int(g.choice([0, 10, 50])),
        "full_well": float(g.choice([1000.0, 4000.0, 20000.0])),
        "read_noise": float(g.choice([0.003, 0.01, 0.02])),
        "bit_depth": bit,
        "black": int(g.choice([0, 64])) if bit > 8 else 0,
        "h264_crf": int(g.choice([0, 0, 0, 23])) if bit == 8 else 0,
        "wall": int(g.choice([0, 12, 24])),
        "ruler": bool(g.random() < 0.6),
        "jitter": float(g.choice([0.0, 0.1, 0.25, 0.5])),
        "downslope": str(g.choice(["+x", "-x", "+y", "-y"])),
    }
    p["look"] = look
    n_s = int(g.choice([256, 320, 384, 512, 512, 640, 768, 1024]))
    n_c = int(g.integers(160, 385))
    p["n_s"], p["n_c"] = n_s, n_c
    v = float(g.uniform(1.5, 6.0))                      # front speed [px frame-1], approx.
    p["n_frames"] = int(min(400, max(80, (n_s * 1.45 + 30) / v)))
    p["fps"] = float(g.choice([500.0, 1000.0, 2000.0]))
    p["m_per_px"] = float(np.exp(g.uniform(np.log(5e-5), np.log(2e-4))))
    return p


def render(p: dict, ablate: tuple[str, ...] = ()):
    look = blindgen.Blind(**p["look"])
    if ablate:
        look = blindgen.ablated(look, *ablate)
    return blindgen.render_blind(p["kind"], seed=p["seed"], n_s=p["n_s"], n_c=p["n_c"],
                                 n_frames=p["n_frames"], fps=p["fps"],
                                 m_per_px=p["m_per_px"], look=look)


def rel(m, t):
    return float(m) / t - 1.0 if t else float("nan")


SIZES = ("area_max", "length_max", "width_max")


def run_case(p: dict, ablate: tuple[str, ...] = ()) -> dict:
    out = {"params": p, "ablate": list(ablate)}
    t_start = time.perf_counter()
    try:
        raw, cal, tr = render(p, ablate)
        out["render_s"] = time.perf_counter() - t_start
        tr = {k: v for k, v in tr.items() if k not in ("series",)}
        out["truth"] = tr
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = granimg.analyze(raw, cal)
        n = int(res.sizes.get("avalanche", 0))
        out["n"] = n
        if n:
            i = int(np.nanargmax(np.nan_to_num(res["area_max"].values)))
            for k in SIZES:
                out[k] = float(res[k].values[i])
                out["e_" + k] = rel(res[k].values[i], tr[k])
                out["e10_" + k] = rel(res[k].values[i], tr[k + "_10"])
            for k in ("u_f", "u_p", "u_p_over_u_f", "u_f_low", "u_f_high", "u_p_low",
                      "u_p_high"):
                out[k] = float(res[k].values[i])
            out["e_u_f"] = rel(out["u_f"], tr["u_f"])
            out["e_u_p"] = rel(out["u_p"], tr["u_p"])
            if "max_at_clip_end" in res:
                out["max_at_clip_end"] = bool(res["max_at_clip_end"].values[i])
    except Exception as exc:  # noqa: BLE001
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["tb"] = traceback.format_exc()[-2000:]
    out["seconds"] = time.perf_counter() - t_start
    out["fail"], out["tight"] = classify(out)
    return out


def classify(o: dict) -> tuple[list[str], list[str]]:
    if "error" in o:
        return ["exception"], ["exception"]
    f, t = [], []
    tr = o["truth"]
    plain = tr["front_in"] >= 40
    if o["n"] == 0:
        return ["missed"], ["missed"]
    if o["n"] > 1:
        f.append("spurious")
        t.append("spurious")
    for k, lim, tight in (("u_f", 0.05, 0.02), ("u_p", 0.10, 0.03)):
        e = o["e_" + k]
        if not plain:
            continue
        if not np.isfinite(e):
            f.append(k + "_nan")
            t.append(k + "_nan")
        else:
            if abs(e) > lim:
                f.append(k + "_err")
            if abs(e) > tight:
                t.append(k + "_err")
    r = o.get("u_p_over_u_f", np.nan)
    if np.isfinite(r) and (r > 1) != (tr["u_p_over_u_f"] > 1):
        f.append("regime")
        t.append("regime")
    for k in SIZES:
        e = min(abs(o["e_" + k]), abs(o["e10_" + k]))
        if e > 0.10:
            f.append("size_" + k.split("_")[0])
        if e > 0.05:
            t.append("size_" + k.split("_")[0])
    return f, t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--step", type=int, default=1)
    ap.add_argument("--out", default="blind_cases.jsonl")
    ap.add_argument("--ids", type=int, nargs="*")
    ap.add_argument("--ablate", nargs="*", default=[])
    ap.add_argument("--ablate-each", action="store_true")
    args = ap.parse_args()
    ids = args.ids if args.ids else range(args.start, args.start + args.n * args.step, args.step)
    runs = [()] + [(k,) for k in blindgen.GROUPS] if args.ablate_each else [tuple(args.ablate)]
    with open(args.out, "a") as fh:
        for cid in ids:
            for ab in runs:
                o = run_case(draw(cid), ab)
                fh.write(json.dumps(o, default=float) + "\n")
                fh.flush()
                p = o["params"]
                nan = float("nan")
                print(f"{cid:4d} {p['kind']:5s} {p['look']['downslope']} {p['n_s']:4d}x{p['n_c']:3d} "
                      f"{'-' + '-'.join(ab) if ab else '':10s} n={o.get('n')} "
                      f"uf={100*o.get('e_u_f', nan):+6.1f} up={100*o.get('e_u_p', nan):+6.1f} "
                      f"A={100*o.get('e_area_max', nan):+6.1f}/{100*o.get('e10_area_max', nan):+6.1f} "
                      f"L={100*o.get('e_length_max', nan):+6.1f}/{100*o.get('e10_length_max', nan):+6.1f} "
                      f"W={100*o.get('e_width_max', nan):+6.1f}/{100*o.get('e10_width_max', nan):+6.1f} "
                      f"{o['seconds']:.1f}s {o['fail']} {o.get('error', '')}", flush=True)


if __name__ == "__main__":
    main()
