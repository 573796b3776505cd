"""The blind renderer's truth (tests/blindgen.py), and the analysis on a few of its cases.

The renderer's own tests check the truth against what it draws (an ideal camera and a
still scene, so that only the kinematics are seen); the stage tests run
``granimg.analyze`` on representative cases of ``benchmarks/blind_sweep.py`` at the issue
tolerances (u_f 2 %, u_p 3 %, sizes 5 %), strict xfails naming the measured cause where
the analysis misses them (docs/methods.md, "A third renderer (blind)").
"""
from __future__ import annotations

import dataclasses
import warnings

import blindgen as bg
import numpy as np
import pytest

import granimg

#: an ideal camera and an empty scene: only the grains and their motion are drawn
IDEAL = dataclasses.replace(bg.Blind(), exposure=0.0, rolling=0.0, vignette=0.0, gradient=0.0,
                            prnu=0.0, hot=0, full_well=0.0, read_noise=0.0, wall=0,
                            ruler=False, jitter=0.0, flow_gain=1.0)


def _moving(raw: np.ndarray, f: int) -> np.ndarray:
    return np.abs(raw[f + 1].astype(float) - raw[f].astype(float)) > 8


def test_truth_front_matches_the_moving_pixels():
    # beads, ideal camera: the leading pixel that changes between frames on the
    # centreline rows is the front X_f (grains move from xi > 0 on)
    raw, cal, tr = bg.render_blind("beads", seed=5, n_s=300, n_c=130, n_frames=120,
                                   look=dataclasses.replace(IDEAL, poly=0.0, irregular=False))
    ge = tr["geometry"]
    c0 = round(ge["c0"])
    v = raw.values
    lead, fr = [], []
    for f in range(20, 80):
        mv = _moving(v, f)[c0 - 2:c0 + 3].any(axis=0)
        idx = np.flatnonzero(mv)
        if idx.size:
            lead.append(idx.max())
            fr.append(f + 1)
    lead, fr = np.array(lead), np.array(fr)
    xf = bg._front(ge, fr)
    # the change reaches at most ~a grain ahead of X_f (the ramp starts at xi = 0 and
    # the grain straddling X_f moves) and never more than 2 grains behind it
    d = lead - xf
    assert np.median(d) == pytest.approx(0.0, abs=ge["U_f"] + 0.6 * 4.0)
    slope = np.polyfit(fr, lead, 1)[0]
    # 2 %: a grain-sized jitter of the leading edge over ~60 frames x ~3 px/frame
    assert slope == pytest.approx(ge["U_f"], rel=0.02)
    assert tr["u_f"] == pytest.approx(ge["U_f"] * cal.m_per_px * cal.fps, rel=1e-12)


def test_truth_footprint_is_where_the_field_moves():
    # the quadrature truth (1/8 px in xi) against counting pixel centres with u > 0 on a
    # 4x finer grid, at three instants: within 1 % (the count's edge error ~ perimeter/4)
    rng = np.random.default_rng(1)
    ge = bg.geometry("sand", rng, 400, 200, 200, bg.Blind(wall=0, ruler=False), 0)
    cc, ss = np.mgrid[0:200 * 4, 0:400 * 4] / 4.0 - 0.375
    for t in (40.0, 90.0, 130.0):
        u = bg.speed_field(ge, t, ss, cc)
        n = (u > 0).sum() / 16.0
        st = bg.footprint_truth(ge, np.array([t]), 400, 200)
        assert n == pytest.approx(st["area"][0], rel=0.01)
        n10 = (u >= 0.1 * ge["U_p"]).sum() / 16.0
        st10 = bg.footprint_truth(ge, np.array([t]), 400, 200, level=0.1)
        assert n10 == pytest.approx(st10["area"][0], rel=0.01)
        assert st10["area"][0] < st["area"][0]


def test_rendered_grains_move_at_the_field_speed():
    # the drawn texture on the centreline just behind the ramp moves by the field's
    # displacement per frame: a 1-D cross-correlation of two frames, within 5 % (the
    # sub-pixel peak of a ~4 px grain texture)
    raw, cal, tr = bg.render_blind("beads", seed=2, n_s=360, n_c=140, n_frames=140,
                                   look=dataclasses.replace(IDEAL, poly=0.0, irregular=False,
                                                            tail=False, growth_w=0.0,
                                                            growth_l=0.0))
    ge = tr["geometry"]
    c0 = round(ge["c0"])
    gap = 4                       # frames: a one-frame shift's parabolic peak is biased
    shifts = []
    for f in (70, 90, 100):
        xf = float(bg._front(ge, f))
        _W, L = bg._sizes(ge, xf)
        lo, hi = int(xf - 0.5 * L), int(xf - 0.2 * L)
        a = raw.values[f, c0 - 1:c0 + 2, lo - 40:hi + 40].astype(float).mean(axis=0)
        b = raw.values[f + gap, c0 - 1:c0 + 2, lo - 40:hi + 40].astype(float).mean(axis=0)
        a, b = a - a.mean(), b - b.mean()
        cor = [np.dot(a[40:-40], b[40 + k:len(b) - 40 + k]) for k in range(30)]
        k = int(np.argmax(cor))
        y0, y1, y2 = cor[k - 1], cor[k], cor[k + 1]
        shifts.append((k + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)) / gap)
    assert np.mean(shifts) == pytest.approx(ge["U_p"], rel=0.05)
    assert tr["u_p"] == pytest.approx(ge["U_p"] * cal.m_per_px * cal.fps, rel=1e-12)


# ------------------------------------------------------------------ the analysis on it
#: two cases of ``benchmarks/blind_sweep.py`` (its draw(3) and draw(8)), spelled out
CASE3 = {"kind": "beads", "seed": 85650, "n_s": 384, "n_c": 231, "n_frames": 126, "fps": 1000.0,
             "m_per_px": 7.502490530654463e-05,
             "look": {"growth_w": 0.6410195721651175, "growth_l": 0.34929722163862065,
                       "alpha": 0.412954370688479, "tail": True, "release": "top",
                       "grain_px": 4.437153894422503, "poly": 0.0, "irregular": False, "specular": True,
                       "body_packing": 0.6399347286592696, "flow_gain": 1.15, "exposure": 0.6,
                       "rolling": 0.0, "vignette": 0.15649127619826483, "gradient": 0.20669607304854548,
                       "prnu": 0.0, "hot": 10, "full_well": 4000.0, "read_noise": 0.01, "bit_depth": 8,
                       "black": 0, "h264_crf": 0, "wall": 0, "ruler": False, "jitter": 0.25, "downslope": "-y"}}
CASE8 = {"kind": "beads", "seed": 326972, "n_s": 384, "n_c": 260, "n_frames": 139, "fps": 1000.0,
             "m_per_px": 0.00012257935801703095,
             "look": {"growth_w": 0.2549686707884134, "growth_l": 0.47312936149201734,
                       "alpha": 1.3438758140354592, "tail": True, "release": "inside",
                       "grain_px": 4.313645619368396, "poly": 0.0, "irregular": False, "specular": True,
                       "body_packing": 0.6931872257723383, "flow_gain": 0.7, "exposure": 0.0,
                       "rolling": 0.2, "vignette": 0.09654085803387291, "gradient": 0.1028580994204519,
                       "prnu": 0.01, "hot": 0, "full_well": 1000.0, "read_noise": 0.01, "bit_depth": 8,
                       "black": 0, "h264_crf": 0, "wall": 24, "ruler": True, "jitter": 0.5, "downslope": "+x"}}


def _analyse(case: dict, **change):
    look = dataclasses.replace(bg.Blind(**case["look"]), **change)
    raw, cal, tr = bg.render_blind(case["kind"], seed=case["seed"], n_s=case["n_s"],
                                   n_c=case["n_c"], n_frames=case["n_frames"], fps=case["fps"],
                                   m_per_px=case["m_per_px"], look=look)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = granimg.analyze(raw, cal)
    i = int(np.nanargmax(np.nan_to_num(res["area_max"].values)))
    return res.isel(avalanche=i), tr


def _sizes_ok(res, tr) -> dict:
    # a size is right when it lies within 5 % of the truth's two regions: no less than
    # 0.95 x the region where u >= 10 % of u_p, no more than 1.05 x the region where
    # u > 0 (a motion detector sees the slowest creeping margins only with a long lag)
    return {k: bool(0.95 * tr[k + "_10"] <= float(res[k]) <= 1.05 * tr[k])
            for k in ("area_max", "length_max", "width_max")}


@pytest.fixture(scope="module")
def case3():
    return _analyse(CASE3)


def test_blind_front_speed(case3):
    # 2 %: the issue's tolerance for u_f (the sweep's 60 cases: median |error| 0.2 %)
    res, tr = case3
    assert float(res["u_f"]) == pytest.approx(tr["u_f"], rel=0.02)
    assert (float(res["u_p_over_u_f"]) < 1) == (tr["u_p_over_u_f"] < 1)


def test_issue_blind_sizes_under_camera_shake(case3):
    # 5 %: the issue's tolerance for sizes, against the nearer truth (_sizes_ok). Was a
    # strict xfail: area -7.5 % of the u >= 10 % region under the shake's changing blur
    # (+0.5 % since stabilize evens it out), then width -5.0 %, of which the teardrop's
    # cornered widest point made most (lateral._edge_spans fitted its flanks as smooth
    # extremes: -3.6 % on the exact footprint); now width -1.8 %
    res, tr = case3
    assert all(_sizes_ok(res, tr).values()), _sizes_ok(res, tr)


def test_blind_sizes_without_camera_shake():
    # the control of the test above (a strict xfail until 2026-12-25): a still camera
    res, tr = _analyse(CASE3, jitter=0.0)
    assert all(_sizes_ok(res, tr).values()), _sizes_ok(res, tr)


def test_issue_blind_particle_speed_cross_profile():
    # 3 %: the issue's tolerance for u_p. The surface speed falls off across
    # ((1 - (c/b)^2)^1.34); read over spacetime's default band (a quarter of the width)
    # u_p was the band's, -3.8 % (with alpha=0 -0.9 %); now the centre's from the band
    # rows' own speeds fitted across (spacetime._centre_speed): -0.6 %
    res, tr = _analyse(CASE8)
    assert float(res["u_p"]) == pytest.approx(tr["u_p"], rel=0.03)


def test_blind_particle_speed_uniform_across():
    # the control of the xfail above: the same case with a speed uniform across
    res, tr = _analyse(CASE8, alpha=0.0)
    assert float(res["u_p"]) == pytest.approx(tr["u_p"], rel=0.03)
