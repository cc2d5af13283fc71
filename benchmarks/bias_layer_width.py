r"""Width of the shear transition layer of the bias extension against alpha and the mesh.

The second gradient gives the yarns an in-plane bending stiffness alpha; the jump of
shear between the zones of the bias extension (DESIGN.md section 8) then spreads over a
layer whose width no longer follows the mesh but grows like sqrt(alpha/K).

Where it is measured. The quarter specimen (x in [0, H/2] pulled, y in [0, W/2], H/W = 2)
has zone A (shear gamma_A) in the triangle (0,0), (W/2,0), (0,W/2), zone B (gamma_A/2)
in (0,W/2), (W/2,0), (H/2,W/2) and zone C (unsheared) at the clamp. The A/B boundary is
the yarn line x + y = W/2. The profile is sampled on its normal through its midpoint
(W/4, W/4), t in [-30, 30] mm (t < 0 in A, t > 0 in B), 25 mm and more from the corners
where three zones meet (the centre line y = 0, used before, crosses the A/C boundary at
such a corner: no 1D layer there).

Why sqrt(alpha/K). Across a yarn line the D2 yarns stay straight and parallel and the D1
yarns bend in the plane: with s the reference arc length along D1 (the normal of the
boundary) and gamma(s) the shear, i12 = sin(gamma), i12,1 = cos(gamma) gamma', i12,2 = 0,
and per unit length of the boundary

    E = int [ t psi(gamma) - T(gamma) + 1/2 alpha cos(gamma)^2 gamma'^2 ] ds,

psi the shear energy per unit volume, t the thickness, T the work of the yarn tension
(the multiplier of the kinematic constraints). Equilibrium: alpha (cos^2 gamma gamma')' =
f(gamma) with f = t psi' - T' vanishing in both zones. Linearised about a zone's shear
gamma_0: gamma - gamma_0 ~ exp(-|s|/l),

    l = sqrt(alpha cos^2(gamma_0) / f'(gamma_0)),   f'(gamma_0) = t K_t(gamma_0) + (tension term),

K_t the tangent shear stiffness (for the interlock's 1/2 K_sh sin^2 gamma:
K_sh cos(2 gamma)). Every factor but alpha is set by the zones' shear, which does not
depend on alpha while l is small against the zones: with s = sqrt(alpha) sigma the
layer equation does not contain alpha, so every width (tanh fit, 10-90 %) is
proportional to sqrt(alpha): exponent 1/2, whatever i12 and the tangent stiffness
do to the prefactor. It is seen only if the layer is resolved (l >~ 2h with P2) and
not cut by the zones (3 l < 30 mm); at alpha = 0 the jump is smeared over the cells
around the yarn line: width ~ h.

Width: the fit gamma(t) = m - (delta/2) tanh((t - t0)/w) over the sampled segment
(w = twice the decay length of the tails), and the 10-90 % width of the fitted step
read off the samples.

Material: the demo's interlock with K_el = 1e5 MPa (K_el/K_sh = 1e6, --K-el). The
first-gradient model has a length of its own: with extensible yarns the jump at alpha = 0
spreads over w0 ~ L sqrt(K_sh/K_el) (stress channelling; measured w0 ~ 1 mm at the
demo's K_el/K_sh = 1e4 and 0.33 mm at 1e5, the same on h = 2.5 and 1.25 mm), and the
layer is a mixture of both mechanisms: the pairwise exponents over alpha = 0.4 - 6.4
rise from 0.31-0.35 (1e4) to 0.39-0.42 (1e5) and 0.42-0.46 (1e6), towards the
inextensible 1/2. The problem is otherwise scale free: w(alpha, s L) = s w(alpha/s^2, L)
(checked at 1e5 with --scale 2: alpha = 25.6 on the doubled specimen gives twice the
width, 11.13 mm, and the same zone shear, 34.7 deg, as alpha = 6.4 on the demo's), so
the exponent is a property of the continuum problem, not of the mesh. Layers wider
than ~L/5 (L = 35 mm from the midpoint to the corners; alpha = 25.6 here) saturate: the zones' shear itself grows with alpha (gamma_A 30 -> 39.5 deg), as the
layers take sheared area away from them at fixed elongation.

Measured on 2026-12-13 (K_el/K_sh = 1e6, 4 steps, central shear 30 deg ideal):

| alpha (N.mm) | h (mm) | w tanh (mm) | w 10-90 (mm) | sqrt(alpha/K_sh t) (mm) | gamma_A | Newton |
|---|---|---|---|---|---|---|
| 0    | 5    | 0.583 | 1.415 | 0  | 29.62 | 47  |
| 0    | 2.5  | 0.267 | 0.706 | 0  | 29.86 | 111 |
| 0    | 1.25 | 0.188 | 0.499 | 0  | 29.94 | 162 |
| 0.4  | 2.5  | 1.654 | 3.768 | 2  | 31.19 | 125 |
| 1.6  | 2.5  | 3.010 | 6.940 | 4  | 32.61 | 105 |
| 6.4  | 2.5  | 5.393 | 12.164 | 8 | 35.49 | 95  |
| 25.6 | 2.5  | 8.038 | 17.529 | 16 | 39.50 | 95 |
| 0.1  | 1.25 | 0.866 | 1.988 | 1  | 30.52 | 146 |
| 0.4  | 1.25 | 1.573 | 3.710 | 2  | 31.17 | 132 |
| 1.6  | 1.25 | 2.982 | 6.918 | 4  | 32.57 | 110 |
| 6.4  | 1.25 | 5.387 | 12.136 | 8 | 35.44 | 101 |

- h = 1.25 mm, alpha = 0.1 to 6.4 (1.8 decades): fitted exponent 0.442 (tanh width),
  0.436 (10-90 %); pairwise 0.43 (0.1-0.4), 0.46 (0.4-1.6), 0.42 (1.6-6.4).
- h = 2.5 mm, alpha = 0.4 to 25.6: 0.384 (the last point saturates; 0.43/0.42 below it).
- the two finest meshes (2.5 -> 1.25 mm): width change 0.10 % (alpha 6.4), 0.94 % (1.6),
  4.9 % (0.4: w = 0.65 h on the coarser mesh, not resolved).
- alpha = 0: 0.583, 0.267, 0.188 mm at h = 5, 2.5, 1.25 (0.12-0.15 h; fitted exponent
  against h 0.82, 1.09 between the two coarse meshes: towards h = 1.25 the channelling
  width w0 ~ 0.1-0.3 mm of the first-gradient model takes over).

Two decades (2026-12-13, the current code with its hourglass control; tables and commands
in benchmarks/reports/bias-layer-width-2decades.md): alpha = 0.064 to 6.4 on h = 1.25, 1,
0.8 and 0.64 mm, fitted exponent 0.448 on the finest mesh (0.446, 0.440, 0.432); width
change 0.8 -> 0.64 mm: 1.59 % (alpha 0.064), 0.47 % (0.16), 0.11 % (0.4), 0.02 % (1.6),
0.00 % (6.4) (1.25 -> 1 mm: 3.9, 1.6, 0.47, 0.04, 0.00 %); alpha = 0: 0.427, 0.362,
0.320, 0.272 mm. With ``--method micromorphic`` (forming.micromorphic) on 1 and 0.8 mm:
exponent 0.449, width change 1.56, 0.48, 0.11, 0.00, 0.00 %.

Run (about 15 minutes on 1 core):

    python benchmarks/bias_layer_width.py [--out DIR] [--only h:alpha,...] [--K-el 1e5]
                                          [--scale 1] [--steps 4] [--from-csv CSV]
                                          [--method interior_penalty|micromorphic]

(default: the pairs of the table). Writes layer_width.csv, layer_width.md and
layer_width.png in DIR.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit

import forming

ROOT = Path(__file__).resolve().parent.parent
K_SH = 0.1                      # MPa, demos/bias-extension.toml
K_EL = 1.0e5                    # MPa: K_el/K_sh = 1e6 (the demo's 1e4 leaves a layer of ~1 mm at alpha = 0)
THICKNESS = 1.0                 # mm
W, H = 100.0, 200.0             # specimen (demos/bias-extension.toml: size = [H, W])
HALF = 30.0                     # mm: half length of the sampled normal segment
SPACING = 0.25                  # mm between samples
DEFAULT_PAIRS = ("5:0,2.5:0,1.25:0,2.5:0.4,2.5:1.6,2.5:6.4,2.5:25.6,"
                 "1.25:0.1,1.25:0.4,1.25:1.6,1.25:6.4")
OFFSETS, N_OFFSETS = 5.0, 21    # normals through -5..5 mm along the yarn line, averaged


def sample_points(scale=1.0, offset=0.0):
    """t (mm) and the reference points on the normal of the A/B yarn line through the
    point ``offset`` mm along the line from its midpoint (specimen ``scale`` times the
    demo's)."""
    t = np.arange(-HALF * scale, HALF * scale + 0.5 * SPACING, SPACING)
    c = scale * W / 4.0
    cx, cy = c - offset / math.sqrt(2.0), c + offset / math.sqrt(2.0)
    pts = [[float(cx + s / math.sqrt(2.0)), float(cy + s / math.sqrt(2.0)), 0.0] for s in t]
    return t, pts


def shear_profile(problem, scale):
    """The shear angle (deg) along the normal, averaged over normals offset along the yarn
    line by -OFFSETS..OFFSETS mm: one normal sees the mesh's cells at one place of the line
    (through a vertex, the discontinuous shear of an alpha = 0 jump switches from one cell
    to the next within a sample); the average sees how the cells the line cuts spread it."""
    from dolfinx import fem

    from forming.results import Probes

    mesh = problem.V.mesh
    S = fem.functionspace(mesh, ("Discontinuous Lagrange", problem.V.ufl_element().degree))
    f = fem.Function(S)
    f.interpolate(fem.Expression(problem.shear_angle_deg(), S.element.interpolation_points))
    offsets = np.linspace(-OFFSETS, OFFSETS, N_OFFSETS)
    profiles = []
    for o in offsets:
        t, pts = sample_points(scale, o)
        profiles.append(Probes(mesh, pts).values(f)[:, 0])
    return t, np.mean(profiles, axis=0)


def step_model(t, m, delta, t0, w):
    return m - 0.5 * delta * np.tanh((t - t0) / w)


def widths(t, g, h):
    """(tanh width w, 10-90 % width, steepest-slope width, gamma_A, gamma_B, t0)."""
    p0 = [0.5 * (g[0] + g[-1]), g[0] - g[-1], 0.0, max(h, 1.0)]
    (m, delta, t0, w), _ = curve_fit(step_model, t, g, p0=p0, maxfev=20000)
    w = abs(w)
    gA, gB = m + 0.5 * abs(delta), m - 0.5 * abs(delta)
    lo, hi = gB + 0.1 * (gA - gB), gB + 0.9 * (gA - gB)
    # the profile falls from A (t < 0) to B (t > 0): the first crossings around t0
    def crossing(level):
        s = np.sign(g - level)
        idx = np.nonzero(s[:-1] != s[1:])[0]
        if idx.size == 0:
            return np.nan
        i = idx[np.argmin(np.abs(t[idx] - t0))]
        return t[i] + (level - g[i]) * (t[i + 1] - t[i]) / (g[i + 1] - g[i])
    w1090 = abs(crossing(lo) - crossing(hi))
    # the steepest slope: the centre of the layer only, blind to the tails and to where the
    # sampled segment ends (w of a tanh step: delta / (2 max |gamma'|))
    wslope = 0.5 * (gA - gB) / np.max(np.abs(np.gradient(g, t)))
    return w, w1090, wslope, gA, gB, t0


def layer_width(alpha, h, out, steps, scale=1.0, K_el=None, method="interior_penalty"):
    L0 = scale * (H - W)
    d2 = 0.5 * (math.sqrt(2.0) * L0 * math.cos(math.radians(30.0)) - L0)   # ideal central shear 30
    over = {"blank.size": [scale * H, scale * W], "blank.mesh_size": h, "process.steps": steps, "output.images": False, "material.K_el": K_EL if K_el is None else K_el,
            "boundary.x_max.displacement": [d2, 0.0, 0.0], "output.probes": [],
            "output.every": 1000, "output.checkpoint_every": 0}
    if alpha > 0:
        over["second_gradient.alpha"] = alpha
        over["second_gradient.method"] = method
    scene = forming.Scene.load(ROOT / "demos" / "bias-extension.toml", overrides=over)
    t0 = time.perf_counter()
    r = forming.run(scene, out=out)
    wall = time.perf_counter() - t0
    t, g = shear_profile(r.problem, scale)
    w, w1090, wslope, gA, gB, tc = widths(t, g, h)
    return {"alpha": alpha, "mesh_size": h, "scale": scale, "K_el": over["material.K_el"], "width_mm": w, "width_10_90_mm": w1090, "width_slope_mm": wslope,
            "l_theory_mm": math.sqrt(alpha / (K_SH * THICKNESS)), "gamma_A": gA, "gamma_B": gB, "t0_mm": tc,
            "converged": r.converged, "dofs": r.summary["dofs"], "newton_iterations": r.summary["newton_iterations"],
            "wall_s": wall}, (t, g)


def exponent(rows, key="width_mm"):
    a = np.log([r["alpha"] for r in rows])
    return float(np.polyfit(a, np.log([r[key] for r in rows]), 1)[0])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="results/benchmarks/layer-width")
    ap.add_argument("--meshes", default="2.5,1.25,0.625")
    ap.add_argument("--alphas", default="0,0.4,1.6,6.4")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--only", default=DEFAULT_PAIRS, help="'h:alpha,...' pairs ('' for every mesh x alpha)")
    ap.add_argument("--from-csv", default=None, help="rewrite the table and the width plot of a layer_width.csv (no runs)")
    ap.add_argument("--K-el", type=float, default=K_EL, help="yarn stiffness K_el, MPa")
    ap.add_argument("--scale", type=float, default=1.0, help="specimen size over the demo's (200 x 100 mm)")
    ap.add_argument("--method", default="interior_penalty", choices=("interior_penalty", "micromorphic"),
                    help="second_gradient.method")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.from_csv:
        with open(args.from_csv) as f:
            rows = [{k: (v == "True" if v in ("True", "False") else float(v)) for k, v in r.items()}
                    for r in csv.DictReader(f)]
        write(rows, {}, out)                      # the plot of the widths (no profiles)
        return rows
    meshes = [float(v) for v in args.meshes.split(",")]
    alphas = [float(v) for v in args.alphas.split(",")]
    pairs = [(h, a) for h in meshes for a in alphas]
    if args.only:
        pairs = [tuple(float(x) for x in p.split(":")) for p in args.only.split(",")]
    rows, profiles = [], {}
    for h, a in pairs:
        row, g = layer_width(a, h, out / f"a{a:g}_h{h:g}_s{args.scale:g}", args.steps, args.scale, args.K_el,
                             args.method)
        rows.append(row)
        profiles[(h, a)] = g
        print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
    write(rows, profiles, out)
    return rows


def write(rows, profiles, out, plot=True):
    with open(out / "layer_width.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = ["| alpha (N·mm) | mesh (mm) | dofs | w tanh (mm) | w 10-90 (mm) | w slope (mm) | "
             "l = sqrt(alpha/K_sh t) (mm) | w / l | gamma_A | gamma_B | Newton | wall (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ratio = r["width_mm"] / r["l_theory_mm"] if r["alpha"] > 0 else float("nan")
        lines.append(f"| {r['alpha']:g} | {r['mesh_size']:g} | {int(r['dofs'])} | {r['width_mm']:.3f} | "
                     f"{r['width_10_90_mm']:.3f} | {r['width_slope_mm']:.3f} | {r['l_theory_mm']:.3f} | {ratio:.3f} | {r['gamma_A']:.2f} | "
                     f"{r['gamma_B']:.2f} | {int(r['newton_iterations'])} | {r['wall_s']:.0f} |")
    meshes = sorted({r["mesh_size"] for r in rows})
    lines.append("")
    for h in meshes:
        pos = [r for r in rows if r["mesh_size"] == h and r["alpha"] > 0]
        if len(pos) >= 2:
            lines.append(f"- mesh {h:g} mm, alpha {min(r['alpha'] for r in pos):g} to {max(r['alpha'] for r in pos):g}: "
                         f"fitted exponent of the width against alpha {exponent(pos):.3f} (tanh), "
                         f"{exponent(pos, 'width_10_90_mm'):.3f} (10-90 %), {exponent(pos, 'width_slope_mm'):.3f} "
                         f"(steepest slope); theory 0.5")
    zero = sorted((r for r in rows if r["alpha"] == 0), key=lambda r: r["mesh_size"])
    if len(zero) >= 2:
        slope = np.polyfit(np.log([r["mesh_size"] for r in zero]), np.log([r["width_mm"] for r in zero]), 1)[0]
        lines.append(f"- alpha = 0: width against the mesh size, fitted exponent {slope:.3f} (follows the mesh: 1); "
                     + ", ".join(f"h {r['mesh_size']:g}: {r['width_mm']:.3f} mm ({r['width_mm'] / r['mesh_size']:.2f} h)"
                                 for r in zero))
    if len(meshes) >= 2:
        h1, h2 = meshes[0], meshes[1]              # the two finest
        for a in sorted({r["alpha"] for r in rows if r["alpha"] > 0}):
            pair = {r["mesh_size"]: r for r in rows if r["alpha"] == a and r["mesh_size"] in (h1, h2)}
            if len(pair) == 2:
                ch = abs(pair[h1]["width_mm"] / pair[h2]["width_mm"] - 1.0) * 100.0
                lines.append(f"- alpha = {a:g}: width change between the two finest meshes ({h2:g} -> {h1:g} mm) "
                             f"{ch:.2f} %")
    (out / "layer_width.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if not plot:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4))
    for h in meshes:
        pos = [r for r in rows if r["mesh_size"] == h and r["alpha"] > 0]
        if pos:
            ax.loglog([r["alpha"] for r in pos], [r["width_mm"] for r in pos], "o-", label=f"h = {h:g} mm")
    pos = sorted({r["alpha"] for r in rows if r["alpha"] > 0})
    if pos:
        ref = [r for r in rows if r["alpha"] > 0 and r["mesh_size"] == meshes[0]] or [r for r in rows if r["alpha"] > 0]
        c = ref[0]["width_mm"] / math.sqrt(ref[0]["alpha"])
        ax.loglog(pos, [c * math.sqrt(a) for a in pos], "k--", lw=0.8, label="slope 1/2")
    ax.set_xlabel("alpha (N·mm)")
    ax.set_ylabel("layer width w (mm)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    if profiles:
        for (h, a), (t, g) in sorted(profiles.items()):
            if h == meshes[0] or a == 0:
                bx.plot(t, g, label=f"alpha {a:g}, h {h:g}")
        bx.set_xlabel("t along the normal of the A/B yarn line (mm)")
        bx.set_ylabel("shear angle (deg)")
    else:                                          # from a csv: the widths against the mesh
        for a in sorted({r["alpha"] for r in rows}):
            pts = sorted((r["mesh_size"], r["width_mm"]) for r in rows if r["alpha"] == a)
            bx.loglog(*zip(*pts), "o-", label=f"alpha {a:g}")
        bx.set_xlabel("mesh size h (mm)")
        bx.set_ylabel("layer width w (mm)")
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "layer_width.png", dpi=120)


if __name__ == "__main__":
    main()
