"""Randomized robustness sweep of the lateral and space-time stages on tests/altgen.py.

    python benchmarks/sweep.py --n 400 --out cases.jsonl        # cases 0..399
    python benchmarks/sweep.py --n 200 --start 1 --step 2 ...   # the odd ids (a 2nd process)
    python benchmarks/sweep.py --ids 17 42 --out again.jsonl     # re-run cases by id

Each case is drawn from its id alone (``np.random.default_rng(id)``): material, seed, a
random :class:`altgen.Look` (grain size, flowing region's gain and contrast, illumination
gradient, flicker, defocus, motion blur, JPEG, 8/12 bit, black level, read noise, every
down-slope axis), field size, front speed (1-6 px/frame), frame rate and scale (units
only), the clip in time (whole, starting mid-passage, ending before the avalanche leaves,
40-130 frames), a window of the view down-slope and/or across, a frame-number offset.
The footage is calibrated, then cut (coords from 0, as a cropped recording); the truth's
sizes are recomputed for the cut clip (altgen.footprint_stats). One JSON line per case:
its params, truth, the measured numbers, relative errors and the failures: exception,
missed, spurious (> 1 track), u_f > 5 %, u_p > 10 % or NaN while the front crosses >= 40
frames of the view, the side of u_p/u_f vs 1, sizes > 10 %. Not a test: it prints and
logs, for the notes.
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
import altgen

from granimg import lateral, spacetime


def draw(case_id: int) -> dict:
    g = np.random.default_rng(case_id)
    p: dict = {"id": case_id, "gen": "altgen"}
    p["kind"] = str(g.choice(["sand", "beads"]))
    p["seed"] = int(g.integers(1, 10**6))
    ds = str(g.choice(["+x", "-x", "+y", "-y"]))
    bit = int(g.choice([8, 8, 12]))
    look = dict(
        grain_px=float(g.uniform(1.8, 4.0)),
        flow_gain=float(g.choice([0.7, 0.85, 1.0, 1.0, 1.15, 1.3])),
        flow_contrast=float(g.uniform(0.6, 1.2)),
        gradient=float(g.uniform(0.0, 0.4)),
        flicker=float(g.choice([0.0, 0.0, 0.02, 0.05, 0.1])),
        blur_px=float(g.choice([0.0, 0.0, 0.0, 1.0, 1.5])),
        subframes=int(g.choice([1, 1, 1, 3])),
        jpeg_quality=int(g.choice([0, 0, 0, 0, 75])) if bit == 8 else 0,
        bit_depth=bit,
        black=int(g.choice([0, 240])) if bit == 12 else 0,
        read_noise=float(g.choice([0.005, 0.01, 0.02, 0.04])),
        downslope=ds,
    )
    p["look"] = look
    n_s = int(g.integers(256, 513))
    n_c = int(g.integers(64, 257))
    p["n_s"], p["n_c"] = n_s, n_c
    v = float(g.uniform(1.0, 6.0))          # front speed [px frame-1], approx.
    travel = n_s * 1.4 + 12
    p["n_frames"] = int(min(600, max(60, travel / v + 1)))
    p["fps"] = float(g.choice([500.0, 1000.0, 2000.0]))
    p["m_per_px"] = float(np.exp(g.uniform(np.log(5e-5), np.log(4e-4))))
    # clip in time: full, start mid-passage, end before it leaves, short window
    mode = str(g.choice(["full", "full", "late_start", "early_end", "short"]))
    n = p["n_frames"]
    if mode == "full":
        t0, t1 = 0, n
    elif mode == "late_start":
        t0, t1 = int(n * g.uniform(0.15, 0.45)), n
    elif mode == "early_end":
        t0, t1 = 0, int(n * g.uniform(0.55, 0.85))
    else:
        length = int(g.integers(40, 130))
        t0 = int(g.integers(0, max(1, n - length)))
        t1 = min(n, t0 + length)
    p["clip"] = mode
    p["t0"], p["t1"] = t0, t1
    # spatial crop (calibrated axes): down-slope window and across window
    crop = str(g.choice(["none", "none", "down", "across", "both"]))
    s0, s1, c0, c1 = 0, n_s, 0, n_c
    if crop in ("down", "both"):
        keep = int(n_s * g.uniform(0.5, 0.9))
        s0 = int(g.integers(0, n_s - keep + 1))
        s1 = s0 + keep
    if crop in ("across", "both"):
        keep = int(n_c * g.uniform(0.6, 0.95))
        c0 = int(g.integers(0, n_c - keep + 1))
        c1 = c0 + keep
    p["crop"] = crop
    p["s0"], p["s1"], p["c0"], p["c1"] = s0, s1, c0, c1
    p["frame_offset"] = int(g.choice([0, 0, 1000, 123457]))
    return p


def geometry(p: dict) -> dict:
    """altgen's first draws (render_alt), replicated: a, b, c0, u_f [px frame-1], s_c0."""
    g = np.random.default_rng(p["seed"])
    n_s, n_c = p["n_s"], p["n_c"]
    a = 0.2 * n_s * g.uniform(0.95, 1.05)
    b = 0.32 * n_c * g.uniform(0.95, 1.05)
    c0 = 0.5 * (n_c - 1) + g.uniform(-0.05, 0.05) * n_c
    delta = 0.0 if p["kind"] == "sand" else 0.02 * 2 * a
    margin = 4.0
    travel = n_s + 2 * a + delta + 2 * margin
    u_f = travel / (p["n_frames"] - 1) * g.uniform(1.0, 1.05)
    s_c0 = -0.5 - margin - a - delta
    return dict(a=a, b=b, c0=c0, delta=delta, u_f=u_f, s_c0=s_c0)


def render(p: dict):
    look = altgen.Look(**p["look"])
    ds = look.downslope
    shape = (p["n_c"], p["n_s"]) if ds[1] == "x" else (p["n_s"], p["n_c"])
    raw, cal, truth = altgen.render_alt(p["kind"], seed=p["seed"], shape=shape,
                                        n_frames=p["n_frames"], fps=p["fps"],
                                        m_per_px=p["m_per_px"], look=look, chunks=64)
    raw = raw.assign_coords(frame=("t", np.asarray(raw["frame"].values) + p["frame_offset"]))
    fr = cal.apply(raw)
    fr = fr.isel(t=slice(p["t0"], p["t1"]), x=slice(p["s0"], p["s1"]),
                 y=slice(p["c0"], p["c1"]))
    mpp = p["m_per_px"]
    fr = fr.assign_coords(x=np.arange(fr.sizes["x"]) * mpp, y=np.arange(fr.sizes["y"]) * mpp)
    fr["x"].attrs.update(units="m", long_name="down-slope distance")
    fr["y"].attrs.update(units="m", long_name="cross-slope distance")
    fr = fr.compute()
    # truth of the cropped clip
    ge = geometry(p)
    assert abs(ge["u_f"] * mpp * p["fps"] - truth["u_f"]) < 1e-9 * truth["u_f"], "geometry replica"
    tt = np.arange(p["t0"], p["t1"])
    s_c = ge["s_c0"] + ge["u_f"] * tt - p["s0"]
    st = altgen.footprint_stats(s_c, c0=ge["c0"] - p["c0"], a=ge["a"], b=ge["b"],
                                delta=ge["delta"], n_s=p["s1"] - p["s0"], n_c=p["c1"] - p["c0"])
    seen = np.flatnonzero(st["area"] > 0)
    # frames the front (the leading point on the axis) is inside the view
    head = s_c + ge["a"] + ge["delta"]
    front_in = int(np.sum((head > 0) & (head < p["s1"] - p["s0"] - 1)))
    tail = s_c - ge["a"]
    tr = dict(u_f=truth["u_f"], u_p=truth["u_p"], ratio=truth["u_p_over_u_f"],
              area_max=float(st["area"].max()) * mpp**2,
              length_max=float(st["length"].max()) * mpp,
              width_max=float(st["width"].max()) * mpp,
              n_seen=int(seen.size), front_in=front_in,
              full_in=int(np.sum((tail > 0) & (head < p["s1"] - p["s0"] - 1))),
              u_f_px=ge["u_f"], a_px=ge["a"], b_px=ge["b"],
              # fraction of the clip's frames where the ellipse touches the view's edges
              )
    return fr, tr


def rel(m, t):
    return float(m) / t - 1.0 if t else float("nan")


def run_case(p: dict) -> dict:
    out = {"params": p}
    t_start = time.perf_counter()
    try:
        fr, tr = render(p)
        out["truth"] = tr
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tracks = lateral.measure(fr)
            sp = spacetime.measure(fr, tracks=tracks)
        out["n_lat"] = int(tracks.sizes["avalanche"])
        out["n_sp"] = int(sp.sizes["avalanche"])
        if out["n_lat"]:
            # the largest track is "the" avalanche
            i = int(np.argmax(tracks["area_max"].values))
            for k in ("area_max", "length_max", "width_max"):
                out["e_" + k] = rel(tracks[k].values[i], tr[k])
        if out["n_sp"]:
            j = int(np.nanargmax(np.nan_to_num(tracks["area_max"].values))) if out["n_lat"] == out["n_sp"] else 0
            out["u_f"] = float(sp.u_f.values[j])
            out["u_p"] = float(sp.u_p.values[j])
            out["e_u_f"] = rel(sp.u_f.values[j], tr["u_f"])
            out["e_u_p"] = rel(sp.u_p.values[j], tr["u_p"])
            out["ratio"] = float(sp.u_p_over_u_f.values[j])
            out["front_status"] = str(sp.front_status.values[j])
            for k in ("u_f_low", "u_f_high", "u_p_low", "u_p_high"):
                out[k] = float(sp[k].values[j])
            if "particle_status" in sp:
                out["particle_status"] = str(sp.particle_status.values[j])
    except Exception as exc:  # noqa: BLE001
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["tb"] = traceback.format_exc()[-2000:]
    out["seconds"] = time.perf_counter() - t_start
    out["fail"] = classify(out)
    return out


def classify(o: dict) -> list[str]:
    f = []
    if "error" in o:
        return ["exception"]
    tr = o["truth"]
    plain = tr["front_in"] >= 40          # the front crosses >= 40 frames of the view
    if o["n_lat"] == 0:
        f.append("missed")
    if o["n_lat"] > 1:
        f.append("spurious")
    if o.get("n_sp", 0):
        if not np.isfinite(o["u_f"]):
            if plain:
                f.append("u_f_nan")
        elif abs(o["e_u_f"]) > 0.05 and plain:
            f.append("u_f_err")
        if not np.isfinite(o["u_p"]):
            if plain:
                f.append("u_p_nan")
        elif abs(o["e_u_p"]) > 0.10 and plain:
            f.append("u_p_err")
        if np.isfinite(o.get("ratio", np.nan)) and (o["ratio"] > 1) != (tr["ratio"] > 1):
            f.append("regime")
    for k in ("area_max", "length_max", "width_max"):
        e = o.get("e_" + k)
        if e is not None and abs(e) > 0.10:
            f.append("size_" + k.split("_")[0])
    return f


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--step", type=int, default=1)
    ap.add_argument("--out", default="sweep_cases.jsonl")
    ap.add_argument("--ids", type=int, nargs="*")
    args = ap.parse_args()
    ids = args.ids if args.ids else range(args.start, args.start + args.n * args.step, args.step)
    with open(args.out, "a") as fh:
        for cid in ids:
            o = run_case(draw(cid))
            fh.write(json.dumps(o, default=float) + "\n")
            fh.flush()
            p = o["params"]
            print(f"{cid:5d} {p['kind']:5s} {p['look']['downslope']} {p['clip']:10s} {p['crop']:6s} "
                  f"n={o.get('n_lat')}/{o.get('n_sp')} uf={100*o.get('e_u_f', float('nan')):+6.1f} "
                  f"up={100*o.get('e_u_p', float('nan')):+6.1f} "
                  f"A={100*o.get('e_area_max', float('nan')):+6.1f} {o['seconds']:.1f}s {o['fail']}",
                  flush=True)


if __name__ == "__main__":
    main()
