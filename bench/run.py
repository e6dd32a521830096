#!/usr/bin/env python3
"""Side-by-side benchmarks: sunline against the tools users would otherwise pick.

One command runs everything on this machine and writes BENCHMARKS.md:

    python3 -m pip install -r bench/requirements.txt      # light peers
    python3 bench/run.py                                   # -> BENCHMARKS.md
    python3 bench/run.py --full                            # + torch (bench/requirements-full.txt)
    python3 bench/run.py --quick --out /tmp/b.md           # a smoke run (CI), a few frames

Everything is measured on the same inputs in one run: the twin writes the frames
(`peers frames`, sunline's own generator) and a campaign store; sunline is timed in-process
(`peers centroid`, `peers fit`: no process start-up or file reading in its figures), and so
is every peer, on arrays already in memory.
"""

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def sh(*cmd, **kw):
    print("$", " ".join(str(c) for c in cmd), flush=True)
    return subprocess.run([str(c) for c in cmd], check=True, **kw)


def stats(t):
    """Median and interquartile range of a list of seconds, in ms."""
    t = np.asarray(t, dtype=float) * 1e3
    return float(np.median(t)), float(np.percentile(t, 25)), float(np.percentile(t, 75))


def fmt_ms(s):
    med, lo, hi = s
    if med < 1.0:
        return f"{med * 1e3:.0f} µs ({lo * 1e3:.0f}–{hi * 1e3:.0f})"
    return f"{med:.2f} ms ({lo:.2f}–{hi:.2f})"


# --- centroiding -------------------------------------------------------------------------

def sep_extract(d, winpos):
    import sep
    f = d.astype(np.float64)
    bkg = sep.Background(f)
    sub = f - bkg.back()
    objs = sep.extract(sub, 5.0, err=bkg.globalrms, minarea=5)
    if not winpos:
        return np.column_stack([objs["x"], objs["y"]])
    x, y, _ = sep.winpos(sub, objs["x"], objs["y"], np.full(len(objs), 1.7))
    return np.column_stack([x, y])


def photutils_segm(d, twodg):
    from astropy.stats import sigma_clipped_stats
    from photutils.centroids import centroid_2dg
    from photutils.segmentation import SourceCatalog, detect_sources
    f = d.astype(np.float64)
    _, med, std = sigma_clipped_stats(f, sigma=3.0)
    sub = f - med
    segm = detect_sources(sub, 5.0 * std, n_pixels=5)
    if segm is None:
        return np.zeros((0, 2))
    cat = SourceCatalog(sub, segm)
    xy = np.column_stack([cat.x_centroid, cat.y_centroid])
    if not twodg:
        return xy
    out = []
    h = 6
    for x, y in xy:
        x0, y0 = int(round(x)) - h, int(round(y)) - h
        if x0 < 0 or y0 < 0 or x0 + 2 * h + 1 > f.shape[1] or y0 + 2 * h + 1 > f.shape[0]:
            out.append((x, y))
            continue
        cx, cy = centroid_2dg(sub[y0:y0 + 2 * h + 1, x0:x0 + 2 * h + 1])
        out.append((x0 + cx, y0 + cy))
    return np.asarray(out)


def numpy_com(d):
    from scipy import ndimage
    f = d.astype(np.float64)
    med = np.median(f)
    sigma = 1.4826 * np.median(np.abs(f - med))
    mask = f > med + 5.0 * sigma
    labels, n = ndimage.label(mask)
    if n == 0:
        return np.zeros((0, 2))
    idx = np.arange(1, n + 1)
    npix = ndimage.sum_labels(mask, labels, idx)
    keep = idx[npix >= 5]  # single hot pixels and short hot columns are not spots
    com = ndimage.center_of_mass(f - med, labels, keep)
    return np.asarray([(c[1], c[0]) for c in com]).reshape(-1, 2)


def score(found, truth, crb, hot_near):
    """Errors of matched spots, misses and false detections (match within 2 px)."""
    errs, misses, false = [], 0, 0
    used = np.zeros(len(found), bool)
    for t in truth:
        if len(found) == 0:
            misses += 1
            continue
        dd = np.hypot(found[:, 0] - t[0], found[:, 1] - t[1])
        k = int(np.argmin(dd))
        if dd[k] <= 2.0 and not used[k]:
            used[k] = True
            if not hot_near:
                errs.append((found[k, 0] - t[0], found[k, 1] - t[1]))
        else:
            misses += 1
    false = int((~used).sum())
    return errs, misses, false


def centroid_bench(work, peers_bin, n_single, n_grid, repeats):
    fdir = work / "frames"
    sh(peers_bin, "frames", fdir, n_single, n_grid)
    sh(peers_bin, "centroid", fdir, repeats)
    truth = json.loads((fdir / "truth.json").read_text())
    w, h = truth["width"], truth["height"]
    frames = np.fromfile(fdir / "frames.u16", dtype="<u2").reshape(-1, h, w)
    meta = truth["frames"]
    ours = json.loads((fdir / "sunline.json").read_text())
    tools = {
        "sunline (find + fit)": None,
        "sunline (find + com)": None,
        "SEP (Background + extract)": lambda d: sep_extract(d, False),
        "SEP + winpos": lambda d: sep_extract(d, True),
        "photutils (detect_sources + SourceCatalog)": lambda d: photutils_segm(d, False),
        "photutils + centroid_2dg on windows": lambda d: photutils_segm(d, True),
        "numpy/scipy thresholded centre of mass": numpy_com,
    }
    rows = {}
    for name, fn in tools.items():
        res = {"single": {"t": [], "errs": [], "miss": 0, "false": 0, "crb": []},
               "grid": {"t": [], "errs": [], "miss": 0, "false": 0, "crb": []}}
        for k, m in enumerate(meta):
            r = res[m["kind"]]
            if fn is None:
                key = "fit" if "fit" in name else "com"
                found = np.asarray(ours[key]["spots"][k]).reshape(-1, 2)
                r["t"].extend(ours[key]["times_s"][k])
            else:
                d = frames[k]
                t0 = time.perf_counter()
                fn(d)  # warm
                warm = time.perf_counter() - t0
                # Slow peers get fewer repetitions (about 50 ms per frame), never fewer than one.
                found = None
                for _ in range(max(1, min(repeats, int(0.05 / max(warm, 1e-9))))):
                    t0 = time.perf_counter()
                    found = fn(d)
                    r["t"].append(time.perf_counter() - t0)
            e, mi, fa = score(np.asarray(found).reshape(-1, 2), m["truth"], m["crb"], m["hot_near"])
            r["errs"].extend(e)
            r["miss"] += mi
            r["false"] += fa
            if not m["hot_near"]:
                r["crb"].extend(m["crb"])
        rows[name] = res
        print(f"{name}: {fmt_ms(stats(res['single']['t']))} per single-spot frame", flush=True)
    floor = stats(ours["floor_s"])
    npt = []
    for k in range(len(meta)):
        d = frames[k]
        for _ in range(repeats):
            t0 = time.perf_counter()
            d.sum(dtype=np.uint32)
            npt.append(time.perf_counter() - t0)
    return rows, floor, stats(npt), len(meta)


# --- geometric calibration ---------------------------------------------------------------

def model3(p, xm, ym, zx, zy):
    fe, a0, b0 = p[0] * 1e-3, p[1], p[2]
    dx = zx - xm + fe * np.tan(b0)
    dy = zy - ym + fe * np.tan(a0) / np.cos(b0)
    beta = -b0 + np.arctan(dx / fe)
    alpha = -a0 + np.arctan2(dy, np.sqrt(fe * fe + dx * dx))
    return alpha, beta


def lsq_bench(data, repeats):
    from scipy.optimize import least_squares
    s = data["trs"]
    xm = np.array([v["x_m"] for v in s])
    ym = np.array([v["y_m"] for v in s])
    ta = np.array([v["alpha"] for v in s])
    tb = np.array([v["beta"] for v in s])
    zx, zy = data["zenith_m"]

    def fun(p):
        a, b = model3(p, xm, ym, zx, zy)
        r = np.empty(2 * len(xm))
        r[0::2] = a - ta
        r[1::2] = b - tb
        return r

    def jac(p):
        fe, a0, b0 = p[0] * 1e-3, p[1], p[2]
        tb0, cb0, ta0 = np.tan(b0), np.cos(b0), np.tan(a0)
        dx = zx - xm + fe * tb0
        dy = zy - ym + fe * ta0 / cb0
        rho2 = fe * fe + dx * dx
        rho = np.sqrt(rho2)
        # β = −b0 + atan(dx/fe)
        u = dx / fe
        k = 1.0 / (1.0 + u * u)
        db_dfe = k * (tb0 * fe - dx) / (fe * fe)
        db_da0 = np.zeros_like(dx)
        db_db0 = -1.0 + k * (1.0 + tb0 * tb0)
        # α = −a0 + atan2(dy, rho); d atan2(y, x) = (x dy − y dx)/(x² + y²)
        q = 1.0 / (rho2 + dy * dy)
        ddy_dfe = ta0 / cb0
        drho_dfe = (fe + dx * tb0) / rho
        da_dfe = q * (rho * ddy_dfe - dy * drho_dfe)
        ddy_da0 = fe / (np.cos(a0) ** 2 * cb0)
        da_da0 = -1.0 + q * rho * ddy_da0
        ddy_db0 = fe * ta0 * np.sin(b0) / cb0 ** 2
        drho_db0 = dx * fe * (1.0 + tb0 * tb0) / rho
        da_db0 = q * (rho * ddy_db0 - dy * drho_db0)
        j = np.zeros((2 * len(xm), 3))
        j[0::2, 0], j[0::2, 1], j[0::2, 2] = da_dfe * 1e-3, da_da0, da_db0
        j[1::2, 0], j[1::2, 1], j[1::2, 2] = db_dfe * 1e-3, db_da0, db_db0
        return j

    p0 = np.array([3.0, 0.0, 0.0])
    # The analytic Jacobian, checked against central differences before it is trusted.
    num = np.column_stack([(fun(p0 + e) - fun(p0 - e)) / (2 * e[i])
                           for i, e in enumerate(np.diag([1e-6, 1e-7, 1e-7]))])
    assert np.allclose(jac(p0), num, rtol=1e-5, atol=1e-9), "analytic Jacobian is wrong"
    times, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = least_squares(fun, p0, jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        times.append(time.perf_counter() - t0)
    return res, times


# --- neural calibration ------------------------------------------------------------------

def scale_of(v):
    lo, hi = float(np.min(v)), float(np.max(v))
    return lo, (hi if hi > lo else lo + 1.0)


def to_unit(v, s):
    return 2.0 * (v - s[0]) / (s[1] - s[0]) - 1.0


def from_unit(u, s):
    return (u + 1.0) * (s[1] - s[0]) / 2.0 + s[0]


def ts_mu(data, predict):
    """μ per axis on TS (DESIGN.md): the mean over pointings of the mean |error|, degrees."""
    la, lb = [], []
    for p in data["ts"]:
        c = np.asarray(p["centroids"])
        a, b = predict(c[:, 0], c[:, 1])
        la.append(np.mean(np.abs(a - p["alpha"])))
        lb.append(np.mean(np.abs(b - p["beta"])))
    return np.degrees(np.mean(la)), np.degrees(np.mean(lb))


def nn_sets(data):
    tr, va = data["trs"], data["tts"]
    x = np.array([[v["x_px"], v["y_px"]] for v in tr])
    xv = np.array([[v["x_px"], v["y_px"]] for v in va])
    sx = [scale_of(x[:, 0]), scale_of(x[:, 1])]
    ux = np.column_stack([to_unit(x[:, i], sx[i]) for i in range(2)])
    uxv = np.column_stack([to_unit(xv[:, i], sx[i]) for i in range(2)])
    targets = {}
    for ax in ("alpha", "beta"):
        t = np.array([v[ax] for v in tr])
        tv = np.array([v[ax] for v in va])
        st = scale_of(t)
        targets[ax] = (to_unit(t, st), to_unit(tv, st), st)
    return ux, uxv, sx, targets


def lm_train(ux, t, uxv, tv, hidden, seed, epochs=1000):
    """trainlm's schedule in numpy: μ = 1e-3, ×0.1 on success, ×10 on failure, early stopping
    after 6 validation failures, the best validation parameters kept."""
    rng = np.random.default_rng(seed)
    beta = 0.7 * np.sqrt(hidden)
    w = rng.uniform(-1, 1, (hidden, 2))
    w = beta * w / np.linalg.norm(w, axis=1, keepdims=True)
    b = rng.uniform(-beta, beta, hidden)
    v = rng.uniform(-0.5, 0.5, hidden)
    p = np.concatenate([w.ravel(), b, v, [0.0]])

    def unpack(p):
        return p[:2 * hidden].reshape(hidden, 2), p[2 * hidden:3 * hidden], p[3 * hidden:4 * hidden], p[-1]

    def forward(p, x):
        w, b, v, c = unpack(p)
        h = np.tanh(x @ w.T + b)
        return h @ v + c, h

    def jacobian(p, x):
        w, b, v, c = unpack(p)
        y, h = forward(p, x)
        g = (1 - h * h) * v
        j = np.empty((len(x), len(p)))
        j[:, 0:2 * hidden:2] = g * x[:, [0]]
        j[:, 1:2 * hidden:2] = g * x[:, [1]]
        j[:, 2 * hidden:3 * hidden] = g
        j[:, 3 * hidden:4 * hidden] = h
        j[:, -1] = 1.0
        return y, j

    mu, fails, best = 1e-3, 0, (np.inf, p)
    it = 0
    for it in range(epochs):
        y, j = jacobian(p, ux)
        e = y - t
        sse = e @ e
        jtj, g = j.T @ j, j.T @ e
        while True:
            step = np.linalg.solve(jtj + mu * np.eye(len(p)), -g)
            q = p + step
            eq = forward(q, ux)[0] - t
            if eq @ eq < sse:
                p, mu = q, mu * 0.1
                break
            mu *= 10
            if mu > 1e10:
                break
        if mu > 1e10:
            break
        ev = forward(p, uxv)[0] - tv
        vm = ev @ ev / len(tv)
        if vm < best[0]:
            best, fails = (vm, p), 0
        else:
            fails += 1
            if fails >= 6:
                break
    return best[1], it + 1, lambda pp, x: forward(pp, x)[0]


def nn_bench(data, full, repeats, seed=2004):
    ux, uxv, sx, targets = nn_sets(data)
    out = {}

    def run(name, trainer):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            preds, iters = {}, []
            for ax in ("alpha", "beta"):
                t, tv, st = targets[ax]
                f, n = trainer(t, tv)
                preds[ax] = (f, st)
                iters.append(n)
            times.append(time.perf_counter() - t0)
        dt = float(np.median(times))

        def predict(x, y):
            u = np.column_stack([to_unit(x, sx[0]), to_unit(y, sx[1])])
            return tuple(from_unit(preds[ax][0](u), preds[ax][1]) for ax in ("alpha", "beta"))
        out[name] = {"time_s": dt, "times_s": times, "iters": iters, "mu": ts_mu(data, predict)}
        print(f"{name}: {dt * 1e3:.0f} ms, TS μ {out[name]['mu'][0]:.4f}°/{out[name]['mu'][1]:.4f}°",
              flush=True)

    def numpy_lm(t, tv):
        p, n, f = lm_train(ux, t, uxv, tv, 25, seed)
        return (lambda u: f(p, u)), n

    def sklearn_lbfgs(t, tv):
        from sklearn.neural_network import MLPRegressor
        m = MLPRegressor(hidden_layer_sizes=(25,), activation="tanh", solver="lbfgs",
                         max_iter=2000, tol=1e-12, alpha=0.0, random_state=seed)
        m.fit(ux, t)
        return m.predict, m.n_iter_

    run("numpy Levenberg–Marquardt (trainlm's schedule, in the bench)", numpy_lm)
    run("scikit-learn MLPRegressor (lbfgs)", sklearn_lbfgs)
    if full:
        import torch

        def torch_lbfgs(t, tv):
            torch.manual_seed(seed)
            net = torch.nn.Sequential(torch.nn.Linear(2, 25), torch.nn.Tanh(),
                                      torch.nn.Linear(25, 1)).double()
            x, y = torch.tensor(ux), torch.tensor(t).unsqueeze(1)
            xv, yv = torch.tensor(uxv), torch.tensor(tv).unsqueeze(1)
            opt = torch.optim.LBFGS(net.parameters(), lr=1.0, max_iter=20, history_size=50,
                                    tolerance_grad=1e-12, tolerance_change=1e-15,
                                    line_search_fn="strong_wolfe")
            best, state, fails, n = np.inf, None, 0, 0

            def closure():
                opt.zero_grad()
                loss = torch.mean((net(x) - y) ** 2)
                loss.backward()
                return loss
            for n in range(1, 101):
                opt.step(closure)
                with torch.no_grad():
                    vm = float(torch.mean((net(xv) - yv) ** 2))
                if vm < best:
                    best, state, fails = vm, [q.clone() for q in net.parameters()], 0
                else:
                    fails += 1
                    if fails >= 6:
                        break
            with torch.no_grad():
                for q, s in zip(net.parameters(), state):
                    q.copy_(s)

            def f(u):
                with torch.no_grad():
                    return net(torch.tensor(u)).numpy()[:, 0]
            return f, n * 20
        run("torch LBFGS (float64, early stopping on TTS)", torch_lbfgs)
    return out


# --- the report --------------------------------------------------------------------------

def machine():
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}, Python {platform.python_version()}, numpy {np.__version__}"


def versions():
    out = []
    for mod in ("scipy", "sep", "photutils", "astropy", "sklearn", "torch"):
        try:
            m = __import__(mod)
            out.append(f"{mod} {m.__version__}")
        except ImportError:
            pass
    return ", ".join(out)


def report(args, cen, lsq, nn, fitdata):
    rows, floor, np_floor, nframes = cen
    md = [
        "# Benchmarks: sunline side by side with its peers",
        "",
        f"Written by `python3 bench/run.py{' --quick' if args.quick else ''}{' --full' if args.full else ''}` "
        f"on {datetime.date.today().isoformat()}: {machine()}; {versions()}.",
        "",
        "Every tool ran on the same inputs in one run, on arrays already in memory (sunline "
        "in-process through `crates/cli/examples/peers.rs`). Times are the median of all "
        "repetitions over all frames, with the interquartile range (peers slower than 50 ms a "
        "frame are repeated less, at least once per frame); absolute times on this "
        "shared machine are noisy (it runs in a fast and a slow phase, about 2× apart), ratios "
        "measured in the same run less so.",
        "",
        f"## Centroiding ({nframes} frames of 512 × 512 u16 from sunline's benchmark generator)",
        "",
        "One spot per frame (a 4-px hole under the 0.53° sun, 200 ke⁻, read noise 20 e⁻, gain "
        "5 e⁻/DN, 3 DN column offsets, 12 hot pixels of 900–4000 DN). Errors against the "
        "generator's truth on frames with no hot pixel within 7 px of the spot; the Cramér–Rao "
        "bound is computed per frame (flux unknown). A spot is found if a detection lies within "
        "2 px; any other detection is false (SEP smooths with its default 3 × 3 kernel, which "
        "turns a single hot pixel into a source of several pixels: its false detections are "
        "the hot pixels).",
        "",
        "| method | time per frame | × sunline fit | bias x / y (px) | RMS x / y (px) | RMS / CRB x / y | missed | false |",
        "|---|---|---|---|---|---|---|---|",
    ]
    ref = stats(rows["sunline (find + fit)"]["single"]["t"])[0]
    for name, r in rows.items():
        s = r["single"]
        e = np.asarray(s["errs"]).reshape(-1, 2)
        crb = np.sqrt(np.mean(np.asarray(s["crb"]) ** 2, axis=0)) if s["crb"] else [np.nan, np.nan]
        bias = e.mean(axis=0) if len(e) else [np.nan] * 2
        rms = np.sqrt((e ** 2).mean(axis=0)) if len(e) else [np.nan] * 2
        st = stats(s["t"])
        md.append(f"| {name} | {fmt_ms(st)} | {st[0] / ref:.1f} | {bias[0]:+.4f} / {bias[1]:+.4f} | "
                  f"{rms[0]:.4f} / {rms[1]:.4f} | {rms[0] / crb[0]:.2f} / {rms[1] / crb[1]:.2f} | "
                  f"{s['miss']} | {s['false']} |")
    md += ["", "The 10 × 10 grid (100 spots 40 px apart), same detector:", "",
           "| method | time per frame | × sunline fit | RMS x / y (px) | missed | false |",
           "|---|---|---|---|---|---|"]
    ref = stats(rows["sunline (find + fit)"]["grid"]["t"])[0]
    for name, r in rows.items():
        g = r["grid"]
        e = np.asarray(g["errs"]).reshape(-1, 2)
        rms = np.sqrt((e ** 2).mean(axis=0)) if len(e) else [np.nan] * 2
        st = stats(g["t"])
        md.append(f"| {name} | {fmt_ms(st)} | {st[0] / ref:.1f} | {rms[0]:.4f} / {rms[1]:.4f} | "
                  f"{g['miss']} | {g['false']} |")
    one = stats(rows["sunline (find + fit)"]["single"]["t"])[0]
    md += ["", "The memory floor, one pass over a 512 × 512 u16 frame (the sum of its pixels): "
           f"Rust {fmt_ms(floor)}, numpy {fmt_ms(np_floor)}. sunline's find + fit on one spot is "
           f"{one / floor[0]:.1f} such passes.", ""]
    res, times = lsq
    sl = fitdata["sunline"]["lsq"]
    st, ss = stats(times), stats(sl["times_s"])
    arcsec = 180 / np.pi * 3600
    md += [
        f"## Geometric calibration: model (3) by least squares on TrS ({len(fitdata['trs'])} averaged pointings)",
        "",
        "| tool | time | Fe (mm) | α0 (°) | β0 (°) | iterations |",
        "|---|---|---|---|---|---|",
        f"| sunline `fit_model3` (LM, analytic Jacobian) | {fmt_ms(ss)} | {sl['fe_mm']:.6f} | "
        f"{np.degrees(sl['alpha0']):.6f} | {np.degrees(sl['beta0']):.6f} | {sl['iterations']} |",
        f"| scipy `least_squares(method='lm')`, analytic Jacobian | {fmt_ms(st)} | {res.x[0]:.6f} | "
        f"{np.degrees(res.x[1]):.6f} | {np.degrees(res.x[2]):.6f} | {res.nfev} evaluations |",
        "",
        f"Agreement: ΔFe {abs(res.x[0] - sl['fe_mm']) * 1e3:.2e} µm, Δα0 "
        f"{abs(res.x[1] - sl['alpha0']) * arcsec:.2e}″, Δβ0 {abs(res.x[2] - sl['beta0']) * arcsec:.2e}″; "
        f"sunline is {st[0] / ss[0]:.1f}× faster. TS μ with sunline's fit: "
        f"{sl['ts_mu_deg'][0]:.4f}° α, {sl['ts_mu_deg'][1]:.4f}° β.",
        "",
        "## Neural calibration: the pair of 2-25-1 case-1 networks (centroid → α, β), TrS, stopped on TTS",
        "",
        "| trainer | wall time (both networks) | epochs / iterations (α, β) | per epoch | TS μ α (°) | TS μ β (°) |",
        "|---|---|---|---|---|---|",
    ]
    sn = fitdata["sunline"]["nn1"]
    st = stats(sn["times_s"])
    md.append(f"| sunline (LM, trainlm's schedule, analytic Jacobian) | {fmt_ms(st)} | "
              f"{sn['epochs'][0]}, {sn['epochs'][1]} | {st[0] / sum(sn['epochs']):.2f} ms | "
              f"{sn['ts_mu_deg'][0]:.4f} | {sn['ts_mu_deg'][1]:.4f} |")
    for name, r in nn.items():
        md.append(f"| {name} | {fmt_ms(stats(r['times_s']))} | {r['iters'][0]}, {r['iters'][1]} | "
                  f"{r['time_s'] * 1e3 / max(1, sum(r['iters'])):.2f} ms | "
                  f"{r['mu'][0]:.4f} | {r['mu'][1]:.4f} |")
    md += ["", "Wall times: the median (interquartile range) of 5 runs for sunline and 3 for each "
           "peer (1 in a quick run), every run from the same seed. The epochs differ because each tool draws its own initial weights (the same "
           "seed is not the same numbers across tools), so the per-epoch time is the like-for-like "
           "figure for the two Levenberg–Marquardt trainers; an L-BFGS iteration is a different, "
           "cheaper step. One restart each, the same seed where the tool takes one; the inputs and outputs "
           "scaled to [−1, 1] on TrS (mapminmax). scikit-learn's lbfgs has no validation-based "
           "early stopping, so it runs to its own tolerance on TrS alone."
           + ("" if args.full else " torch is left out of this run (`--full` adds it)."), ""]
    return "\n".join(md)


QUICK_PLAN = """
[campaign]
name = "bench-quick"
sensor = "paper-prototype"
acquisitions = 5
[exposure]
mode = "auto"
[zenith]
alpha_deg = 0.0
beta_deg = 0.0
[[set]]
name = "TrS"
grid = { alpha = { from = -16.5, to = 1.5, step = 3.0 }, beta = { from = -1.5, to = 16.5, step = 3.0 } }
[[set]]
name = "TTS"
grid = { alpha = { from = -5.0, to = 1.0, step = 1.0 }, beta = { from = -1.0, to = 5.0, step = 1.0 } }
[[set]]
name = "TS"
grid = { alpha = { from = -16.1, to = 0.4, step = 3.3 }, beta = { from = -0.4, to = 16.1, step = 3.3 } }
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a smoke run: few frames, a small campaign")
    ap.add_argument("--full", action="store_true", help="also torch (bench/requirements-full.txt)")
    ap.add_argument("--out", default=str(ROOT / "BENCHMARKS.md"))
    ap.add_argument("--work", default=None, help="scratch folder (default: a temporary one)")
    args = ap.parse_args()
    import tempfile
    work = Path(args.work or tempfile.mkdtemp(prefix="sunline-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    sh("cargo", "build", "--release", "--locked", "-p", "sunline", "--bin", "sunline",
       "--example", "peers", cwd=ROOT)
    target = ROOT / "target" / "release"
    peers_bin, sunline = target / "examples" / "peers", target / "sunline"
    n_single, n_grid, repeats = (6, 2, 3) if args.quick else (200, 20, 20)
    cen = centroid_bench(work, peers_bin, n_single, n_grid, repeats)
    db = work / "campaign.sqlite"
    if db.exists():
        db.unlink()
    if args.quick:
        (work / "plan.toml").write_text(QUICK_PLAN)
        sh(sunline, "campaign", "run", work / "plan.toml", "--db", db, "-q")
    else:
        sh(sunline, "campaign", "run", "paper-campaign", "--db", db, "-q")
    sh(peers_bin, "fit", db, work / "fit.json", 3 if args.quick else 20)
    fitdata = json.loads((work / "fit.json").read_text())
    lsq = lsq_bench(fitdata, 3 if args.quick else 20)
    nn = nn_bench(fitdata, args.full, 1 if args.quick else 3)
    Path(args.out).write_text(report(args, cen, lsq, nn, fitdata))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
