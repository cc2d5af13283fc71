"""Pictures and plots of a run: the deformed blank coloured by shear angle (pyvista,
offscreen), the blank's outline against the initial one, and force against stroke."""

from __future__ import annotations

import os

import numpy as np
from mpi4py import MPI

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


def _gathered_grid(fields):
    """(cells, types, points, shear) of the whole blank on rank 0, from every rank's part."""
    from dolfinx import plot

    fields.update()
    V = fields.shear.function_space
    topo, types, x = plot.vtk_mesh(V)
    u = fields.u3.x.array.reshape(-1, 3)
    comm = V.mesh.comm
    parts = comm.gather((topo, types, x + u[: len(x)], fields.shear.x.array[: len(x)].copy()), root=0)
    if comm.rank != 0:
        return None
    cells, cell_types, points, values = [], [], [], []
    offset = 0
    for topo, types, pts, vals in parts:
        t = topo.copy()
        # vtk topology: [n, i0, ..., n, i0, ...] with a constant n per cell type here
        i = 0
        while i < len(t):
            n = t[i]
            t[i + 1:i + 1 + n] += offset
            i += n + 1
        cells.append(t)
        cell_types.append(types)
        points.append(pts)
        values.append(vals)
        offset += len(pts)
    return np.concatenate(cells), np.concatenate(cell_types), np.concatenate(points), np.concatenate(values)


def shear_picture(fields, path, quarter=False):
    import pyvista

    data = _gathered_grid(fields)
    if data is None:
        return
    pyvista.OFF_SCREEN = True
    cells, types, pts, vals = data
    grid = pyvista.UnstructuredGrid(cells, types, pts)
    grid.point_data["shear angle (deg)"] = np.abs(vals)
    meshes = [grid]
    if quarter:
        for sx, sy in ((-1, 1), (1, -1), (-1, -1)):
            m = grid.copy()
            m.points = m.points * np.array([sx, sy, 1.0])
            meshes.append(m)
    plotter = pyvista.Plotter(off_screen=True, window_size=(1200, 900))
    for m in meshes:
        plotter.add_mesh(m, scalars="shear angle (deg)", cmap="viridis", show_edges=False,
                         clim=[0.0, max(float(np.abs(vals).max()), 1e-6)], show_scalar_bar=m is meshes[0])
    plotter.view_isometric()
    plotter.screenshot(str(path))
    plotter.close()


def force_plot(history, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [c for c in history.columns if c.endswith("_force_N") or c.endswith("_reaction_N")]
    if not cols:
        return
    stroke = history.column("stroke_mm")
    fig, ax = plt.subplots(figsize=(6, 4))
    for c in cols:
        ax.plot(stroke, history.column(c), marker=".", label=c)
    ax.set_xlabel("stroke (mm)")
    ax.set_ylabel("force (N)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def wrinkle_map(gauge, path, quarter=False):
    """The wrinkles of ``gauge`` (forming.results.WrinkleGauge) seen from above: each
    material point at its current x, y, coloured by its short-wave height (mm)."""
    if gauge.probes is None:
        return
    x, w = gauge.field()                                   # collective: every rank
    if gauge.problem.V.mesh.comm.rank != 0:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lim = max(float(np.abs(w).max()), 1e-12)
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    mirrors = ((1, 1), (-1, 1), (1, -1), (-1, -1)) if quarter else ((1, 1),)
    for sx, sy in mirrors:
        sc = ax.scatter(sx * x[:, 0], sy * x[:, 1], c=w, s=2, cmap="RdBu_r", vmin=-lim, vmax=lim,
                        rasterized=True, linewidths=0)
    i = int(np.argmax(np.abs(w)))
    ax.plot(x[i, 0], x[i, 1], "k+", ms=12, label=f"largest: {abs(w[i]):.3g} mm")
    fig.colorbar(sc, ax=ax, label="wrinkle height (mm)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(f"waves shorter than {gauge.length:g} mm (output.wrinkle_length)", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def outline_plot(problem, path):
    """The blank's boundary nodes, initial and final, seen from above."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from dolfinx import mesh as dmesh

    V = problem.V
    msh = V.mesh
    fdim = msh.topology.dim - 1
    facets = dmesh.exterior_facet_indices(msh.topology)
    from dolfinx import fem

    dofs = fem.locate_dofs_topological(V, fdim, facets)
    nloc = V.dofmap.index_map.size_local
    dofs = dofs[dofs < nloc]
    X = V.tabulate_dof_coordinates()[dofs]
    U = problem.u.x.array.reshape(-1, problem.kin.ncomp)[dofs]
    x = X.copy()
    x[:, : problem.kin.ncomp] += U[:, :3] if problem.kin.ncomp == 3 else U
    if problem.kin.kind == "solid":
        keep = np.abs(X[:, 2] - problem.kin.z_bottom) < 1e-9
        X, x = X[keep], x[keep]
    parts = msh.comm.gather((X, x), root=0)
    if msh.comm.rank != 0:
        return
    X = np.concatenate([p[0] for p in parts])
    x = np.concatenate([p[1] for p in parts])
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(X[:, 0], X[:, 1], ".", ms=2, color="0.6", label="initial")
    ax.plot(x[:, 0], x[:, 1], ".", ms=2, color="C3", label="final")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def make_images(process, history):
    out = process.out
    p = process.problem
    from forming.results import FieldWriter  # noqa: F401

    fields = getattr(process, "fields", None)
    if fields is not None:
        shear_picture(fields, out / "shear.png", quarter=process.scene["blank"]["symmetry"] == "quarter")
    if process.comm.rank == 0:
        force_plot(history, out / "force.png")
    outline_plot(p, out / "outline.png")
    wrinkles = getattr(process, "wrinkles", None)
    if wrinkles is not None:
        wrinkle_map(wrinkles, out / "wrinkles.png", quarter=process.scene["blank"]["symmetry"] == "quarter")
