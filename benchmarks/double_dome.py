"""The double-dome benchmark (issue 15, Build item 4; Khan et al. 2010): demos/double-dome.toml
(yarns 0/90) and demos/double-dome-45.toml (+-45) against the kinematic pin-jointed net of
the same punch (forming/net_drape.py), computed independently of the finite elements.

    python benchmarks/double_dome.py [--out DIR] [--report-only] [--set KEY=VALUE ...]
                                     [--net-length 2.5] [--report PATH]

Runs both demos (``forming run SCENE --out DIR/NAME``, unless --report-only: then it reads
DIR/NAME as they are), and writes the report (default benchmarks/reports/double-dome.md)
with its pictures beside it (benchmarks/reports/double-dome/*.png):

- per run: exit, stroke reached, increments, Newton iterations, wall time, nodes, the
  largest shear, the punch force at the end and at its largest, the wrinkle amplitude;
- the shear angle along the two symmetry lines (y = 0, x = 0) and the diagonal x = y,
  ours against the net's (reference coordinates of the flat blank), as a table and a plot;
- the blank's outline (draw-in at the edges' midpoints and the corner; the net's outline
  beside ours: where the inextensible net puts the blank's edge);
- the punch force against the stroke;
- the shear maps, ours beside the net's (the formed blank seen from above), and the map of
  the difference on the reference blank, with the largest differences located.

The net drapes the punch's surface (meshes/double_dome.py's height field) offset by half
the blank's thickness along its normal (the mid-surface of a blank pressed on the punch,
where the finite elements' shell contact puts it: gap = d - t/2), from the first contact
point (0, 0), generators along the yarns: for 0/90 the mirror lines y = 0 and x = 0
(geodesics by symmetry), for +-45 the geodesics at +-45 degrees. The finite elements'
shear is per cell at the cell's centre (forming.export.draped, the run's checkpoint), the
net's bilinear between its nodes at the same reference points.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
DEMOS = {"double-dome": "0/90", "double-dome-45": "±45"}
HALF = (235.0, 135.0)                 # the quarter blank, reference x and y extents (mm)
Z_CLOSED = -58.0                       # the punch's nose at the end of the 60 mm stroke (scene frame)
LOCKED = 60.0                          # the glass fabric's shear curve ends here (demos' material.shear)


def load_geometry():
    spec = importlib.util.spec_from_file_location("double_dome", ROOT / "meshes" / "double_dome.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run(name, out, sets):
    cmd = [sys.executable, "-m", "forming", "run", str(ROOT / "demos" / f"{name}.toml"), "--out", str(out),
           "--quiet", "--set", "output.images=true"]
    for s in sets:
        cmd += ["--set", s]
    env = dict(os.environ, OMP_NUM_THREADS="1", VTK_DEFAULT_OPENGL_WINDOW="vtkEGLRenderWindow")
    return subprocess.run(cmd, cwd=ROOT, env=env).returncode


def fe_state(results):
    """(summary, history rows, draped blank (the full part), reference cell centres (m, 2),
    reference and current outline of the quarter (k, 2) each) of a finished run."""
    from forming.export import draped
    from forming.results import read_history

    rows = read_history(results / "history.csv")
    if (results / "summary.json").is_file():
        summary = json.loads((results / "summary.json").read_text())
    else:                                   # a run still going (or killed): its last checkpoint
        meta = json.loads((results / "checkpoint" / "meta.json").read_text())
        summary = {"converged": None, "steps": int(meta["step"]), "partial": True,
                   "newton_iterations": int(meta["newton_iterations"]),
                   "time_s": {"total": rows[int(meta["step"])]["wall_s"]}, "cells": None,
                   "dofs": 3 * len(np.load(results / "checkpoint" / "state.npz")["u__X"])}
        rows = rows[: int(meta["step"]) + 1]   # the history up to the checkpoint's state
    d = draped(results)
    ref_nodes = d.nodes - d.displacement
    corners = d.cells[:, :4]
    centre = ref_nodes[corners].mean(axis=1)[:, :2]
    return summary, rows, d, ref_nodes, centre


def wall_time(rows):
    """The run's wall time from its history: a restarted run's clock starts again at the
    restart (wall_s drops), so the parts are added (each up to the state it went on from)."""
    w = [r["wall_s"] for r in rows]
    return sum(a for a, b in zip(w[:-1], w[1:]) if b < a) + w[-1]


def outline_points(ref_nodes, cur_nodes):
    """The quarter's free edges x = 235 and y = 135: (reference, current) nodes, ordered."""
    q = (ref_nodes[:, 0] > -1e-6) & (ref_nodes[:, 1] > -1e-6)
    ex = q & np.isclose(ref_nodes[:, 0], HALF[0], atol=1e-6)
    ey = q & np.isclose(ref_nodes[:, 1], HALF[1], atol=1e-6)
    a = np.flatnonzero(ex)[np.argsort(ref_nodes[ex, 1])]
    b = np.flatnonzero(ey)[np.argsort(-ref_nodes[ey, 0])]
    idx = np.concatenate([a, b])
    return ref_nodes[idx, :2], cur_nodes[idx]


def region(dd, p):
    """Where a formed point is, by the punch's height f at its (x, y) (the punch frame): on
    the flange (beyond the punch's outline), the base fillet (the punch's R22 and the die's
    R20 entry), the side, the nose; on the ridge, the blend or a dome."""
    x, y = abs(float(p[0])), abs(float(p[1]))
    f = float(dd.surface(np.array(x), np.array(y))[0])
    part = "ridge" if x <= dd.X_RIDGE else ("dome" if x >= dd.X_DOME else "ridge-dome blend")
    if f >= dd.BASE - 1e-9:
        return "flange (on the die's top plane)"
    if f > dd.Z_D1:
        return f"base fillet ({part}: punch R22 / die entry R20)"
    if f < 0.5:
        return f"punch nose ({part})"
    return f"punch side ({part}, {f:.0f} mm above the nose)"


def largest_differences(centre, diff, cur, k=5, apart=25.0):
    """Indices of the k largest |diff| at least ``apart`` mm from each other (reference)."""
    order = np.argsort(-np.abs(np.nan_to_num(diff, nan=0.0)))
    picked = []
    for i in order:
        if not np.isfinite(diff[i]):
            continue
        if all(np.hypot(*(centre[i] - centre[j])) > apart for j in picked):
            picked.append(i)
        if len(picked) == k:
            break
    return picked


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "results" / "bench-double-dome"))
    ap.add_argument("--report", default=str(ROOT / "benchmarks" / "reports" / "double-dome.md"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--net-length", type=float, default=2.5, help="the net's segment length (mm)")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--results", action="append", default=[], metavar="NAME=DIR",
                    help="read demo NAME's results from DIR instead of OUT/NAME (with --report-only)")
    ap.add_argument("--notes", default=None, metavar="PATH",
                    help="a markdown file appended to the report (how the runs were made)")
    args = ap.parse_args()

    import time

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    from forming import net_drape as nd
    from forming.weight import pressure

    out = Path(args.out)
    report = Path(args.report)
    pics = report.with_suffix("")
    pics.mkdir(parents=True, exist_ok=True)
    dd = load_geometry()
    rc = {}
    for name in DEMOS:
        if not args.report_only:
            rc[name] = run(name, out / name, args.set)

    # --- the nets -----------------------------------------------------------------------
    nets, net_time = {}, {}
    for name, label in DEMOS.items():
        import tomllib

        scene = tomllib.loads((ROOT / "demos" / f"{name}.toml").read_text())
        t = float(scene["blank"]["thickness"])
        surface = nd.HeightField(dd.surface, offset=0.5 * t)
        t0 = time.perf_counter()
        nets[name] = nd.drape(surface, scene["blank"]["yarn_angles"], args.net_length, (0.0, HALF[0], 0.0, HALF[1]))
        net_time[name] = time.perf_counter() - t0

    def net_scene(X):
        """Net positions (punch frame, nose z = 0) in the scene frame at the closed punch."""
        return X + np.array([0.0, 0.0, Z_CLOSED])

    # --- the finite elements ------------------------------------------------------------
    fe = {}
    given = dict(r.split("=", 1) for r in args.results)
    for name in DEMOS:
        d = Path(given.get(name, out / name))
        if (d / "history.csv").is_file() and (d / "checkpoint" / "meta.json").is_file():
            fe[name] = fe_state(d)

    lines = ["# The double dome (issue 15): demos/double-dome.toml (0/90) and demos/double-dome-45.toml (±45)", "",
             "Written by `python benchmarks/double_dome.py` (" + (" ".join(sys.argv[1:]) or "no arguments") + ").",
             "The kinematic net: forming/net_drape.py on meshes/double_dome.py's punch surface offset by t/2 "
             f"(the blank's mid-surface on the punch), segments {args.net_length:g} mm, from the first contact point "
             "(0, 0); its computing time " + ", ".join(f"{DEMOS[n]} {net_time[n]:.1f} s" for n in DEMOS) + ".", ""]

    missing = [n for n in DEMOS if n not in fe]
    if missing:
        lines += ["**Status:** no run with a checkpoint for " + ", ".join(f"`demos/{n}.toml`" for n in missing)
                  + f" in `{out}`: the finite-element columns and panels below are empty for "
                  "them (the net's are complete).", ""]

    short = {n: fe[n][1][-1]["stroke_mm"] for n in fe if fe[n][1][-1]["stroke_mm"] < 60.0 - 1e-6}
    if short:
        lines += ["**Status:** " + "; ".join(
            f"`demos/{n}.toml` at {v:.1f} mm of the 60 mm stroke" + (" (its last checkpoint)" if fe[n][0].get("partial")
                                                                    else "") for n, v in short.items())
                  + ". The net is the closed punch's (60 mm): where ours is short of the full stroke its blank is "
                  "not on the tools yet, and the differences below include the stroke still to go (the 'where' "
                  "column names the part of the tools under the formed point's x, y).", ""]

    # --- the runs -----------------------------------------------------------------------
    lines += ["## The runs", "",
              "| yarns | exit | stroke mm | increments | Newton its | wall s | nodes (quarter) | cells | max shear deg | "
              "punch force at the end N | largest punch force N | wrinkle amplitude at the end mm | largest mm |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, label in DEMOS.items():
        if name not in fe:
            lines.append(f"| {label} | {rc.get(name, 'not run')} | (no finished run with a checkpoint in {out / name}) "
                         "| | | | | | | | | | |")
            continue
        s, rows, d, ref_nodes, centre = fe[name]
        last = rows[-1]
        F = [r["punch_force_N"] for r in rows]
        W = [r["wrinkle_amplitude_mm"] for r in rows]
        nodes = int(s.get("dofs", 0)) // 3
        status = "partial: its last checkpoint" if s.get("partial") else (0 if s.get("converged") else 3)
        lines.append(f"| {label} | {rc.get(name, status)} | {last['stroke_mm']:.2f} | "
                     f"{s.get('steps')} | {s.get('newton_iterations')} | {wall_time(rows):.0f} | {nodes} | "
                     f"{s.get('cells')} | {last['max_shear_deg']:.1f} | {F[-1]:.1f} | {max(F):.1f} | {W[-1]:.3f} | "
                     f"{max(W):.3f} |")
    lines += ["", "Forces are for the full blank (4x the quarter's). Nodes: the shell's displacement nodes of the quarter "
              "(degree 2).", ""]

    # --- energies: what the stabilization took -------------------------------------------
    lines += ["## Energies: the stabilization's share", "",
              "The punch's work W = ∫ F ds (the history's punch force against the stroke, trapezoids), the blank's "
              "strain energy U (energy_mJ), the pseudo-viscous stabilization's dissipated energy D "
              "(stabilization_energy_mJ) at the end: D / U is the history's stabilization_ratio, D / W the share of "
              "the punch's work (and so, on average over the stroke, of the punch force) that the stabilization "
              "took rather than the fabric, the friction or the blank's weight. The punch's base plane (it covers "
              "the die plate: meshes/double_dome.py) at the end: the flange's nodes beyond the punch's outline that "
              "touch it, and its force on them (the penalty pressure K (-g) lumped on the quarter's nodes, a "
              "rough estimate, full blank).", "",
              "The stabilization's force on the blank, S = F_punch + weight - F_die (the blank's vertical "
              "balance: the mirror planes carry no vertical force), is its share of the punch force at a stroke.", "",
              "| yarns | W mJ | U mJ | D mJ | D / U | D / W | weight N | S / F_punch at 30 mm | at 50 mm | at the end | "
              "flange nodes | lifted > 0.1 mm | touching the base plane | its force N (of the punch's) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, label in DEMOS.items():
        if name not in fe:
            continue
        s, rows, d, ref_nodes, centre = fe[name]
        st = np.array([r["stroke_mm"] for r in rows])
        F = np.array([r["punch_force_N"] for r in rows])
        W = float(np.sum(0.5 * (F[1:] + F[:-1]) * np.diff(st)))          # N mm = mJ
        last = rows[-1]
        U, D = last["energy_mJ"], last.get("stabilization_energy_mJ", 0.0)
        X = d.nodes
        R0 = ref_nodes
        q = (R0[:, 0] > -1e-6) & (R0[:, 1] > -1e-6)
        f = dd.surface(X[:, 0], X[:, 1])[0]
        flat = q & (f >= dd.BASE - 1e-9)
        base = dd.BASE + dd.CLEARANCE - last["stroke_mm"]                 # the base plane's z now
        pen = X[:, 2] + 0.5 - base                                      # t/2: the mid-surface contact
        lifted = int(np.sum(X[flat, 2] - 0.5 > 0.1))
        touch = int(np.sum(pen[flat] > -1e-3))
        ran = s.get("scene") or {}
        K = ran.get("contact", {}).get("stiffness", 1.0)                # the run's penalty, N/mm^3
        Fb = 4.0 * K * float(np.sum(np.clip(pen[flat], 0.0, None))) * (HALF[0] * HALF[1] / q.sum())
        m = ran.get("blank", {}).get("areal_mass") or 0.0
        weight = pressure(m) * 4.0 * HALF[0] * HALF[1]                  # N, the full blank
        Fd = np.array([r["die_force_N"] for r in rows])

        def share(at):
            i = int(np.argmin(np.abs(st - at)))
            return f"{(F[i] + weight - Fd[i]) / F[i]:.3f}" if F[i] > 0 else "(no contact)"
        lines.append(f"| {label} | {W:.1f} | {U:.1f} | {D:.1f} | {D / U if U > 0 else float('nan'):.2f} | "
                     f"{D / W if W > 0 else float('nan'):.2f} | {weight:.3f} | {share(30.0)} | {share(50.0)} | "
                     f"{share(st[-1])} | {int(flat.sum())} | {lifted} | {touch} | {Fb:.1f} (of {F[-1]:.1f}) |")
    lines.append("")

    # --- shear along the lines ------------------------------------------------------------
    s_line = np.linspace(0.0, 1.0, 201)
    paths = {"y = 0 (along x)": np.column_stack([HALF[0] * s_line, 0 * s_line]),
             "x = 0 (along y)": np.column_stack([0 * s_line, HALF[1] * s_line]),
             "diagonal x = y": np.column_stack([HALF[1] * s_line, HALF[1] * s_line])}
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    table = ["## Shear along the symmetry lines and the diagonal (degrees; reference position of the flat blank)", "",
             "| line | position mm | " + " | ".join(f"{DEMOS[n]} ours | {DEMOS[n]} net" for n in DEMOS) + " |",
             "|---|---|" + "---|---|" * len(DEMOS)]
    from scipy.interpolate import LinearNDInterpolator

    fe_interp = {}
    for name in fe:
        _, _, d, _, centre = fe[name]
        fe_interp[name] = LinearNDInterpolator(centre, d.shear_deg)
    for ax, (lab, P) in zip(axes, paths.items()):
        r = np.hypot(P[:, 0], P[:, 1])
        for k, name in enumerate(DEMOS):
            ax.plot(r, nets[name].shear_at(P), "--", color=f"C{k}", label=f"{DEMOS[name]} net")
            if name in fe_interp:
                ax.plot(r, fe_interp[name](P), "-", color=f"C{k}", label=f"{DEMOS[name]} ours")
        ax.set_title(lab)
        ax.set_xlabel("distance from the centre, reference (mm)")
        ax.grid(alpha=0.3)
        for i in range(0, len(P), 25):
            vals = []
            for name in DEMOS:
                ours = float(fe_interp[name](P[i][None])[0]) if name in fe_interp else float("nan")
                vals += [f"{ours:.1f}", f"{float(nets[name].shear_at(P[i])):.1f}"]
            table.append(f"| {lab} | {r[i]:.0f} | " + " | ".join(vals) + " |")
    axes[0].set_ylabel("shear angle (deg)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(pics / "shear-lines.png", dpi=110)
    plt.close(fig)
    lines += table + ["", f"![shear along the lines]({pics.name}/shear-lines.png)", ""]

    # --- outlines (draw-in) ---------------------------------------------------------------
    fig, axes = plt.subplots(1, len(DEMOS), figsize=(12, 4.2))
    lines += ["## The blank's outline (draw-in)", "",
              "Draw-in: how far the edge's point moved towards the centre, in the plane (mm).", "",
              "| yarns | point (reference) | ours | net |", "|---|---|---|---|"]
    for ax, name in zip(axes, DEMOS):
        net = nets[name]
        eref = np.concatenate([np.column_stack([np.full(60, HALF[0]), np.linspace(0, HALF[1], 60)]),
                               np.column_stack([np.linspace(HALF[0], 0, 80), np.full(80, HALF[1])])])
        xn = net_scene(net.position_at(eref))
        ax.plot([0, HALF[0], HALF[0]], [HALF[1], HALF[1], 0], color="0.6", label="initial")
        ax.plot(xn[:, 0], xn[:, 1], "--", color="C1", label="net")
        if name in fe:
            _, _, d, ref_nodes, _ = fe[name]
            R, C = outline_points(ref_nodes, d.nodes)
            ax.plot(C[:, 0], C[:, 1], "-", color="C0", label="ours")
        for p in [(HALF[0], 0.0), (0.0, HALF[1]), HALF]:
            p = np.array(p)
            xnet = net_scene(net.position_at(p))
            dn = np.hypot(*p) - np.hypot(*xnet[:2]) if p.all() else float(p.max() - abs(xnet[:2]).max())
            do = float("nan")
            if name in fe:
                k = np.argmin(np.linalg.norm(R - p, axis=1))
                do = np.hypot(*p) - np.hypot(*C[k, :2]) if p.all() else float(p.max() - abs(C[k, :2]).max())
            lines.append(f"| {DEMOS[name]} | ({p[0]:g}, {p[1]:g}) | {do:.1f} | {dn:.1f} |")
        ax.set_aspect("equal")
        ax.set_title(f"{DEMOS[name]}: outline at the end")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(pics / "outlines.png", dpi=110)
    plt.close(fig)
    lines += ["", f"![outlines]({pics.name}/outlines.png)", ""]

    # --- punch force ----------------------------------------------------------------------
    fig, ax = plt.subplots(figsize=(6, 4))
    for k, name in enumerate(DEMOS):
        if name in fe:
            rows = fe[name][1]
            ax.plot([r["stroke_mm"] for r in rows], [r["punch_force_N"] for r in rows], "-o", ms=2,
                    color=f"C{k}", label=DEMOS[name])
    ax.set_xlabel("stroke (mm)")
    ax.set_ylabel("punch force, full blank (N)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(pics / "punch-force.png", dpi=110)
    plt.close(fig)
    lines += ["## Punch force", "", f"![punch force]({pics.name}/punch-force.png)", ""]

    # --- shear maps: ours beside the net's, and the difference ----------------------------
    lines += ["## Shear maps: ours beside the net's", ""]
    for name in DEMOS:
        net = nets[name]
        fig, axes = plt.subplots(1, 3, figsize=(16, 4.2))
        vmax = 60.0
        X = net_scene(net.X)
        ref = net.reference
        inside = (ref[..., 0] >= -1e-9) & (ref[..., 1] >= -1e-9) & (ref[..., 0] <= HALF[0] + 1e-9) \
            & (ref[..., 1] <= HALF[1] + 1e-9)
        g = np.where(inside, np.abs(net.shear_deg), np.nan)
        ax = axes[1]
        ok = np.isfinite(g) & np.all(np.isfinite(X), axis=-1)
        sc = ax.scatter(X[ok][:, 0], X[ok][:, 1], c=g[ok], s=2, cmap="viridis", vmin=0, vmax=vmax)
        ax.set_title(f"{DEMOS[name]}: the kinematic net, |shear| (deg)")
        fig.colorbar(sc, ax=ax)
        ax = axes[0]
        if name in fe:
            _, _, d, ref_nodes, centre = fe[name]
            q = (centre[:, 0] > 0) & (centre[:, 1] > 0)
            polys = d.nodes[d.cells[q][:, :4]][:, :, :2]
            pc = PolyCollection(polys, array=np.abs(d.shear_deg[q]), cmap="viridis", clim=(0, vmax))
            ax.add_collection(pc)
            fig.colorbar(pc, ax=ax)
            ax.set_title(f"{DEMOS[name]}: ours (finite elements), |shear| (deg)")
            diff = np.abs(d.shear_deg) - np.abs(net.shear_at(centre))
            ax2 = axes[2]
            polys_ref = ref_nodes[d.cells[q][:, :4]][:, :, :2]
            lim = max(5.0, float(np.nanpercentile(np.abs(diff[q]), 99)))
            pc2 = PolyCollection(polys_ref, array=diff[q], cmap="RdBu_r", clim=(-lim, lim))
            ax2.add_collection(pc2)
            fig.colorbar(pc2, ax=ax2)
            ax2.set_title(f"{DEMOS[name]}: ours - net, |shear| (deg), on the flat blank")
            ax2.set_xlim(0, HALF[0])
            ax2.set_ylim(0, HALF[1])
            ax2.set_aspect("equal")
        for ax in axes[:2]:
            ax.set_xlim(0, HALF[0])
            ax.set_ylim(0, HALF[1])
            ax.set_aspect("equal")
        fig.tight_layout()
        fig.savefig(pics / f"shear-{name}.png", dpi=110)
        plt.close(fig)
        lines += [f"### {DEMOS[name]}", "", f"![shear maps {DEMOS[name]}]({pics.name}/shear-{name}.png)", ""]
        finite = np.isfinite(net.shear_deg[inside])
        at = ref[np.unravel_index(np.nanargmax(g), g.shape)]
        locked = np.nansum(g > LOCKED)
        lines += [f"The net: largest |shear| {np.nanmax(g):.1f}° at the reference ({at[0]:.0f}, {at[1]:.0f}) mm "
                  f"(formed: {region(dd, X[np.unravel_index(np.nanargmax(g), g.shape)])}); "
                  f"{(~finite).sum()} of {finite.size} nodes not placed (a cell that could not close); "
                  f"{int(locked)} nodes ({locked / max(finite.sum(), 1):.1%}) sheared beyond {LOCKED:g}° (the end of "
                  "the fabric's shear curve: a pin-jointed net has no locking angle, the fabric does; there the net "
                  "is not a prediction).", ""]
        if name in fe:
            q = (centre[:, 0] > 0) & (centre[:, 1] > 0)
            cur = d.centroid
            ok = q & np.isfinite(diff)
            lines += [f"Ours - net over the quarter: mean {np.nanmean(diff[ok]):+.2f}°, mean |.| "
                      f"{np.nanmean(np.abs(diff[ok])):.2f}°, the largest:", "",
                      "| reference x, y mm | formed x, y, z mm | where | ours deg | net deg | ours - net |",
                      "|---|---|---|---|---|---|"]
            idx = np.flatnonzero(ok)
            for i in largest_differences(centre[idx], diff[idx], cur[idx]):
                j = idx[i]
                lines.append(f"| {centre[j, 0]:.0f}, {centre[j, 1]:.0f} | {cur[j, 0]:.0f}, {cur[j, 1]:.0f}, "
                             f"{cur[j, 2]:.1f} | {region(dd, cur[j])} | {d.shear_deg[j]:.1f} | "
                             f"{float(net.shear_at(centre[j])):.1f} | {diff[j]:+.1f} |")
            lines.append("")
    lines += ["## Why ours and the net differ", "",
              "What each leaves out, and where it shows (the tables above locate the largest differences and "
              "name the part of the tools they are on):", "",
              "1. The net is a geometric mapping: inextensible yarns, free joints, no shear stiffness, no friction, "
              "laid from its two generators outwards. Ours minimises the energy of the shear curve (steep past "
              "45°: 0.061 MPa at 45°, 0.259 at 60°), the yarn tension, the bending, contact and friction. Where "
              "the net shears past about 45° ours shears less and the fabric stretches, slides or wrinkles instead "
              "(for ±45: y = 0 beyond the domes, where the net reaches 89.9°, locked yarns that no fabric follows).",
              "2. The net lies on the punch everywhere (offset t/2, the blank's mid-surface on it). Ours touches "
              "the punch only where it is pushed: across the 2 mm clearance the blank bridges from the punch's R22 "
              "base fillet to the die's R20 entry, and over the side walls it may hang off the punch. Around the "
              "base fillets the two differ in position and so in shear.",
              "3. The flange: a plane does not change a net, so the net's flange keeps the shear its cells had when "
              "they left the punch, and its outline is where inextensible yarns must come from. Ours is drawn in "
              "against the die's friction (μ = 0.1) and its flange, free with no holder, lifts (bent up around the die's "
              "R20 entry by the fabric's bending stiffness, against its weight) and wrinkles; the punch's base "
              "plane, 2 mm above the die's top plane when closed, flattens what is lifted into the last 1 mm "
              "(the energies' table: the nodes that touch it and its force), and its friction holds it there.",
              "4. ±45: the generators are the geodesics at ±45° from the centre, one kinematic choice; the fabric's "
              "yarns through the centre are not held on them (the mirror lines are not yarns), its field is the "
              "energy's minimiser, so away from the ridge the two differ most for ±45.",
              "5. The pseudo-viscous stabilization of the runs (process.stabilization, needed without a holder: "
              "the lifted flange has no definite position for a quasi-static solver) takes part of the punch's "
              "work: D / W in the energies' table. The blank's weight (blank.areal_mass) lets it be 10x smaller "
              "than without (1e-6: 1e-5 was needed without weight). The net has neither.",
              "6. The weight sags the blank into the cavity before the punch reaches it (about 8 mm, carried by "
              "its bending alone), so ours meets the punch later and less at once than the net, which starts "
              "from the first contact point.", ""]
    if args.notes:
        lines += [Path(args.notes).read_text().rstrip(), ""]
    report.write_text("\n".join(lines) + "\n")
    print(f"wrote {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
