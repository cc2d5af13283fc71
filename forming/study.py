"""``forming study``: accuracy against cost over variants of a scene.

Every combination of the ``--vary`` values is run. The keys are of two kinds:

- **discretisation keys** (:data:`DISCRETISATION`: the mesh size, the degree, the number of
  steps, the penalty stiffness, the solver tolerances) change how well the same physics is
  resolved. Along a sequence of one such key (every other key fixed) the study estimates
  the error of every variant: Richardson extrapolation with the observed order for three
  levels or more, the difference with an assumed order for two, the difference to the
  best level for the degree and the tolerances (:func:`richardson`, :func:`sequence_errors`).
  ``{q}_diff`` is the difference to the most accurate variant of the same physics (the
  most unknowns, then the most steps).
- **physical keys** (every other key) change the physics: the report shows each quantity
  against the parameter with the cost of each run, and ``{q}_diff`` is the change against
  the baseline (the value that switches the effect off, ``0``/``false``/``"off"``, when it
  is among the values, else the first value).
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import tomllib
from pathlib import Path

from mpi4py import MPI

from forming.results import atomic_write_text
from forming.scene import SceneError

QUANTITIES = ("max_shear_deg", "mean_shear_deg", "wrinkle_amplitude_mm", "energy_mJ")


def is_quantity(column: str) -> bool:
    """A history column the study reports: the global quantities, tool forces, boundary
    reactions and the probes' displacements and shear."""
    return column in QUANTITIES or column.endswith("_force_N") or column.endswith("_reaction_N") or (
        column.startswith("probe") and column.endswith(("_mm", "_deg")))

#: discretisation key -> how its value maps to a level: "h" (a size: the value), "1/v"
#: (a count or a stiffness: its inverse), "p" (the degree: difference to the highest),
#: "tol" (a solver tolerance: difference to the tightest)
DISCRETISATION = {"blank.mesh_size": "h", "blank.degree": "p", "blank.layers": "1/v", "process.steps": "1/v",
                  "contact.stiffness": "1/v", "solver.rtol": "tol", "solver.atol": "tol"}

#: relative variation below which a sequence is "converged to the solver tolerance": the
#: quantities are outputs of a Newton solve to rtol 1e-8 (default) or tighter, so their
#: scatter between levels that change nothing (the steps of a path-independent problem)
#: is of that order; 1e-7 keeps such noise from being extrapolated
NOISE = 1e-7
#: how far (in order) an observed order may lie outside the expected range and still be
#: called asymptotic (the issue's "within 0.3 of what the element gives")
ORDER_SLACK = 0.3
#: absolute variation (in the quantity's unit: mm, degrees, N, mJ) below which a
#: sequence is zero to round-off: a displacement on a mirror plane is 1e-16 mm, any
#: physical difference in these units is many orders above 1e-10
NOISE_ABS = 1e-10
#: the statuses of a sequence that is not in the asymptotic range (not extrapolated)
FLAGGED = ("not monotone", "off order", "not converging")
OFF_VALUES = (0, 0.0, False, "off", "none", "false")


def key_kind(key: str) -> str:
    """'discretisation' or 'physical'."""
    return "discretisation" if key in DISCRETISATION else "physical"


def parse_vary(items):
    """['blank.mesh_size=4,2,1', ...] -> {'blank.mesh_size': [4, 2, 1], ...}; SceneError
    (exit 2) for a malformed item, a key given twice or a value repeated."""
    vary = {}
    problems = []
    for item in items:
        if "=" not in item:
            problems.append(("--vary", item, "KEY=V1,V2,... e.g. blank.mesh_size=4,2"))
            continue
        key, raw = item.split("=", 1)
        key = key.strip()
        values = []
        for tok in _split_top(raw):
            try:
                values.append(tomllib.loads(f"v = {tok}")["v"])
            except tomllib.TOMLDecodeError:
                values.append(tok.strip())
        if not key or not values:
            problems.append(("--vary", item, "KEY=V1,V2,... with at least one value"))
        elif key in vary:
            problems.append(("--vary", item, f"each key once ({key} is already varied: put all its values in one --vary)"))
        elif len({repr(v) for v in values}) < len(values):
            problems.append(("--vary", item, "distinct values (a value is repeated)"))
        elif DISCRETISATION.get(key) in ("h", "1/v", "tol") and not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in values):
            problems.append(("--vary", item, f"positive numbers for the discretisation key {key}"))
        else:
            vary[key] = values
    if problems:
        raise SceneError(problems)
    return vary


def _split_top(raw):
    """Split on commas outside brackets: '[0,0,-50],[0,0,-60]' -> two lists."""
    out, depth, cur = [], 0, ""
    for ch in raw:
        depth += ch == "["
        depth -= ch == "]"
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    if cur.strip():
        out.append(cur)
    return out


# --- error estimates -------------------------------------------------------------------

def observed_order(h, f):
    """The order p of f(h) = f0 + C h^p through three levels h[0] > h[1] > h[2] (any
    ratios), or None when the differences change sign (not monotone) or no p in
    (0.01, 30) fits."""
    d1, d2 = f[0] - f[1], f[1] - f[2]
    if d1 == 0 or d2 == 0 or (d1 > 0) != (d2 > 0):
        return None
    target = math.log(d1 / d2)

    def g(p):   # log((h0^p - h1^p) / (h1^p - h2^p)), increasing in p
        return math.log((h[0] ** p - h[1] ** p) / (h[1] ** p - h[2] ** p))

    lo, hi = 0.01, 30.0
    if not g(lo) <= target <= g(hi):
        return None
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if g(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


def richardson(h, f, expected=(1.0, 2.0)):
    """Error estimate of a sequence of levels ``h`` (sizes: smaller is finer) with values
    ``f``. Returns a dict: ``value`` (the extrapolated value, or the finest one when not
    extrapolated), ``order`` (observed, or assumed with two levels), ``orders`` (of every
    consecutive triple, coarse to fine), ``status`` and ``errors`` (each level's estimated
    error, in the order of ``h``).

    status: "extrapolated" (>= 3 levels, monotone, observed order of the three finest
    within ``expected`` +- ORDER_SLACK), "not monotone" / "off order" (not in the
    asymptotic range: not extrapolated; the finest's error is its difference to the next
    level, every other level's its difference to the finest plus that), "not converging" (the same, when
    the differences grow: no positive order), "two levels, assumed order" (extrapolated
    with the lower expected order), "converged to solver tolerance" (the variation is
    below NOISE relative or NOISE_ABS absolute), "one level".
    """
    idx = sorted(range(len(h)), key=lambda i: -h[i])          # coarse to fine
    hs, fs = [float(h[i]) for i in idx], [float(f[i]) for i in idx]
    n = len(hs)
    out = {"value": fs[-1], "order": None, "orders": [], "status": "one level", "errors": [math.nan] * n}
    if n == 1 or not all(math.isfinite(v) for v in fs):
        if n > 1:
            out["status"] = "not finite"
        return out
    scale = max(abs(v) for v in fs)
    # not extrapolated: the finest's error is taken as its difference to the next level (what
    # first order with a ratio 2 gives), every other level's as its difference to the finest
    # plus that (the triangle inequality: |f_i - f*| <= |f_i - f_n| + |f_n - f*|)
    e_fin = abs(fs[-1] - fs[-2])
    errors_diff = [abs(v - fs[-1]) + e_fin for v in fs[:-1]] + [e_fin]
    if max(fs) - min(fs) <= NOISE * scale + NOISE_ABS:
        out.update(status="converged to solver tolerance", errors=errors_diff)
    elif n == 2:
        p = expected[0]
        f0 = fs[1] + (fs[1] - fs[0]) / ((hs[0] / hs[1]) ** p - 1)
        out.update(value=f0, order=p, status="two levels, assumed order", errors=[abs(v - f0) for v in fs])
    else:
        out["orders"] = [observed_order(hs[i:i + 3], fs[i:i + 3]) for i in range(n - 2)]
        p = out["orders"][-1]
        out["order"] = p
        # monotone over every level (a coarse level out of line is a sequence not yet in
        # its asymptotic range, even when the three finest happen to be monotone)
        diffs = [fs[i] - fs[i + 1] for i in range(n - 1)]
        if any(d == 0 for d in diffs) or len({d > 0 for d in diffs}) > 1:
            out.update(status="not monotone", errors=errors_diff)
        elif p is None:
            out.update(status="not converging (the differences do not shrink)", errors=errors_diff)
        elif not expected[0] - ORDER_SLACK <= p <= expected[1] + ORDER_SLACK:
            out.update(status="off order", errors=errors_diff)
        else:
            c = (fs[-2] - fs[-1]) / (hs[-2] ** p - hs[-1] ** p)
            f0 = fs[-1] - c * hs[-1] ** p
            out.update(value=f0, status="extrapolated", errors=[abs(v - f0) for v in fs])
    back = [0] * n
    for j, i in enumerate(idx):
        back[i] = j
    out["errors"] = [out["errors"][back[i]] for i in range(len(h))]
    return out


#: the ratio of the yarns' tensile to the in-plane shear stiffness above which a fabric is
#: "nearly inextensible": its shear field jumps across yarn lines (the bias extension's
#: zone boundaries, the edges of a draped region; Pipkin's ideal fibre-reinforced
#: materials), smoothed only over a stress channel of width ~ L sqrt(K_sh/K_el) (Everstine
#: and Pipkin 1971): 0.1 L at 100, 0.01 L at the bias extension's 1e4, below any mesh
KINK_RATIO = 100.0


def stiffness_ratio(material):
    """The yarns' tensile over the in-plane shear stiffness of a validated ``[material]``
    (interlock: K_el/K_sh; fabric: the tension curve's steepest slope over the shear
    curve's first, per radian; svk-orthotropic: max(E1, E2)/G12), None for another model."""
    m = material
    if "K_el" in m and "K_sh" in m:
        return m["K_el"] / m["K_sh"]
    if m.get("model") == "fabric":
        def slopes(c, x, y, scale=1.0):
            return [(c[y][k + 1] - c[y][k]) / ((c[x][k + 1] - c[x][k]) * scale) for k in range(len(c[x]) - 1)]
        tension = max(slopes(m["tension"], "strain", "stress"))
        shear = slopes(m["shear"], "angle", "stress", math.pi / 180.0)[0]
        return tension / shear if shear > 0 else math.inf
    if "E1" in m and "G12" in m:
        return max(m["E1"], m.get("E2", m["E1"])) / m["G12"]
    return None


def expected_order(key, scene_data):
    """(lowest, highest, why): the orders the key's error should converge at.

    The mesh size, elements of degree p: on a smooth solution h^p (gradients: shear,
    wrinkles, point values) to h^2p (the energy, reactions). A nearly inextensible fabric
    (:data:`KINK_RATIO`) is not smooth at the mesh's scale: where a yarn line across which
    the shear jumps cuts the cells, the displacement's kink is approximated to h^1/2 in
    the energy norm whatever the degree, so the energy, the reactions and the interior
    values (polluted by the global error) converge at h^1: the range starts at 1, and a
    sequence converging at 1 is in its asymptotic range (the bias extension on a
    structured mesh: 0.89 to 1.14, benchmarks/reports/bias-extension-study.md). The steps:
    1 (incremental, path-dependent) to 2; the penalty stiffness 1 (interpenetration ~ 1/k);
    the layers of a solid like its mesh size."""
    if key in ("blank.mesh_size", "blank.layers"):
        p = scene_data["blank"]["degree"]
        ratio = stiffness_ratio(scene_data["material"])
        if ratio is not None and ratio >= KINK_RATIO:
            return (1.0, 2.0 * p, f"1 where the yarn-line kinks of a nearly inextensible fabric (yarns {ratio:.3g} "
                    f"times stiffer than shear) cut the cells, to {2 * p:g} (degree {p}) on a smooth solution")
        return (float(p), 2.0 * p, f"degree {p} on a smooth solution: {p} for gradients to {2 * p} for energies "
                "and reactions")
    if key == "process.steps":
        return (1.0, 2.0, "incremental steps: 1 (path-dependent) to 2")
    return (1.0, 1.0, "the penalty's interpenetration ~ 1/stiffness")


def _level(key, value):
    kind = DISCRETISATION[key]
    return float(value) if kind in ("h", "tol") else 1.0 / float(value)


def sequences(rows, keys):
    """For each discretisation key varied, the sequences along it: lists of row indices
    (converged rows only) with every other key equal."""
    out = []
    for k in keys:
        if key_kind(k) != "discretisation":
            continue
        others = [o for o in keys if o != k]
        groups = {}
        for i, r in enumerate(rows):
            if r.get("converged") is True:
                groups.setdefault(tuple(repr(r[o]) for o in others), []).append(i)
        for members in groups.values():
            if len(members) >= 2:
                out.append((k, members))
    return out


def estimate(rows, keys, qcols, scene_data):
    """Fill each row's ``{q}_err`` (the largest estimate over the sequences it is in;
    NaN outside any) and return the sequences' analyses for the report."""
    analyses = []
    for r in rows:
        for q in qcols:
            r[f"{q}_err"] = math.nan
    for k, members in sequences(rows, keys):
        kind = DISCRETISATION[k]
        vals = [rows[i][k] for i in members]
        for q in qcols:
            fs = [rows[i].get(q, math.nan) for i in members]
            if kind in ("p", "tol"):      # no power law: the best level is the estimate
                best = max(range(len(vals)), key=lambda j: vals[j]) if kind == "p" else \
                    min(range(len(vals)), key=lambda j: vals[j])
                others = [j for j in range(len(vals)) if j != best]
                nxt = max(others, key=lambda j: vals[j]) if kind == "p" else min(others, key=lambda j: vals[j])
                errs = [abs(fs[j] - fs[best]) for j in range(len(vals))]
                errs[best] = abs(fs[best] - fs[nxt])
                a = {"value": fs[best], "order": None, "orders": [], "errors": errs,
                     "status": "difference to the " + ("highest degree" if kind == "p" else "tightest tolerance")}
                exp = None
            else:
                exp = expected_order(k, scene_data(rows[members[0]]))
                a = richardson([_level(k, v) for v in vals], fs, exp[:2])
            a.update(key=k, quantity=q, members=members, values=vals, f=fs, expected=exp and exp[:2],
                     expected_why=exp and exp[2])
            analyses.append(a)
            for i, e in zip(members, a["errors"]):
                if not math.isnan(e) and not e <= rows[i][f"{q}_err"]:
                    rows[i][f"{q}_err"] = e
    return analyses


# --- targets -------------------------------------------------------------------------

def parse_targets(items, vary, scenes):
    """['max_shear_deg=1', 'punch_force_N=2%'] -> [(quantity, tol, relative)]; SceneError
    (exit 2, before anything runs) for a malformed item, a quantity no variant reports,
    a tolerance that is not a positive number, or no discretisation key to estimate with."""
    problems, out = [], []
    known = set(QUANTITIES)
    for sc in scenes:
        known |= {f"{t['name']}_force_N" for t in sc["tools"]}
        known |= {f"{b['where']}_reaction_N" for b in sc["boundary"]}
        known |= {f"probe{k}_{c}" for k in range(len(sc["output"].get("probes") or []))
                  for c in ("ux_mm", "uy_mm", "uz_mm", "shear_deg")}
    for item in items:
        q, sep, tol = item.partition("=")
        q, tol = q.strip(), tol.strip()
        rel = tol.endswith("%")
        try:
            value = float(tol[:-1] if rel else tol)
        except ValueError:
            value = math.nan
        if not sep or not q:
            problems.append(("--target", item, "QUANTITY=TOL or QUANTITY=TOL%, e.g. max_shear_deg=1"))
        elif q not in known:
            problems.append(("--target", item, f"a quantity of the study: one of {', '.join(sorted(known))}"))
        elif not (math.isfinite(value) and value > 0):
            problems.append(("--target", item, "a positive tolerance, in the quantity's unit or with % (relative)"))
        else:
            out.append((q, value / 100 if rel else value, rel))
    if out and not any(key_kind(k) == "discretisation" for k in vary):
        problems.append(("--target", " ".join(items), "a study with a discretisation key in --vary (one of "
                         + ", ".join(DISCRETISATION) + "): only those give error estimates"))
    if problems:
        raise SceneError(problems)
    return out


def recommend(rows, targets, analyses, keys=()):
    """The cheapest converged variant (wall time) whose estimated error meets every
    target, as (index, text); (None, text) naming the key to refine when none does."""
    if not targets:
        return None, ""

    def tol(r, q, t, rel):
        ref = [a["value"] for a in analyses if a["quantity"] == q and rows.index(r) in a["members"]]
        return t * abs(ref[0] if ref else r[q]) if rel else t

    ok = [i for i, r in enumerate(rows) if r.get("converged") is True and all(
        r.get(f"{q}_err", math.nan) <= tol(r, q, t, rel) for q, t, rel in targets)]
    if ok:
        best = min(ok, key=lambda i: rows[i]["wall_s"])
        flagged = sorted({a["quantity"] for a in analyses if best in a["members"] and any(
            a["quantity"] == q for q, _, _ in targets) and a["status"] != "extrapolated"})
        settings = "".join(f"{k} = {rows[best][k]}, " for k in keys if k in rows[best])
        return best, (f"The cheapest variant meeting every target is variant {best} "
                      f"({settings}{rows[best]['wall_s']:.3g} s)." + (
                          f" Its estimates of {', '.join(flagged)} are not from an extrapolation in the asymptotic "
                          "range (see the error estimates): differences between levels, to be taken with care."
                          if flagged else ""))
    # none: the target worst missed by the most accurate variant, and the key whose
    # sequence carries its error
    conv = [i for i, r in enumerate(rows) if r.get("converged") is True]
    if not conv:
        return None, "No variant converged: no variant meets the targets."
    worst, key, ratio = None, None, -1.0
    for q, t, rel in targets:
        for i in conv:
            e = rows[i].get(f"{q}_err", math.nan)
            lim = tol(rows[i], q, t, rel)
            r = e / lim if lim > 0 else math.inf
            if math.isnan(e):
                r = math.inf
            best_here = min((rows[j].get(f"{q}_err", math.inf) for j in conv), default=math.inf)
            if e == best_here and r > ratio:
                ks = [a["key"] for a in analyses if a["quantity"] == q and i in a["members"]
                      and abs(a["errors"][a["members"].index(i)] - e) <= 0]
                worst, key, ratio = q, (ks[0] if ks else None), r
    text = "No variant meets every target"
    if worst is not None:
        text += f": {worst} misses it by a factor {ratio:.3g} even on its best variant"
        if key:
            text += f"; refine {key} next (beyond the finest value studied)"
    return None, text + "."


# --- running -------------------------------------------------------------------------

def _jsonable(obj):
    import json

    from forming.results import json_default

    return json.loads(json.dumps(obj, default=json_default))


def complete_summary(folder: Path, scene):
    """The summary.json of a run of ``scene`` that reached its end (converged or failed
    with exit 3, not stopped for a restart) in ``folder``, else None."""
    import json

    try:
        s = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if s.get("stopped_for_restart") or s.get("scene") != _jsonable(scene.data):
        return None
    return s


def _row(i, keys, combo, summary, exit_code=None):
    row = {k: v for k, v in zip(keys, combo)}
    if summary is None:
        row.update(variant=i, dofs="", wall_s=math.nan, steps="", newton_iterations="", compile_s=math.nan,
                   assembly_ms_per_iteration=math.nan, effects_ms={}, converged=False,
                   status=f"failed (exit {exit_code})")
        return row
    final = summary["final"]
    row.update({"variant": i, "dofs": summary["dofs"], "wall_s": summary["time_s"]["total"],
                "steps": summary["steps"], "newton_iterations": summary["newton_iterations"],
                "compile_s": summary["time_s"].get("compile", math.nan),
                "assembly_ms_per_iteration": sum((summary.get("assembly_per_iteration_ms") or {}).values()) or math.nan,
                "effects_ms": dict(summary.get("assembly_per_iteration_ms") or {}),
                "converged": summary["converged"],
                "status": "converged" if summary["converged"] else "not converged (exit 3)"})
    for q in final:
        if is_quantity(q):
            row[q] = final[q]
    return row


def _child_env():
    """The children's environment: one thread each for OpenMP and the BLAS unless the
    user set them (N processes on N cores: threads beyond one per process only compete)."""
    import os

    env = dict(os.environ)
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(k, "1")
    return env


def _child_command(scene, overrides, folder, quiet):
    import json
    import sys

    spec = {"raw": scene.raw, "base": str(scene.source.parent if scene.source else Path(".")),
            "source": str(scene.source) if scene.source else None,
            "overrides": [[k, v] for k, v in overrides], "out": str(folder), "quiet": quiet}
    return [sys.executable, "-m", "forming.study", json.dumps(_jsonable(spec))]


def run_study(scene, vary: dict, out=None, quiet=True, comm=MPI.COMM_WORLD, targets=(), jobs=1, progress=print):
    """Run (or reuse) every variant, estimate the errors, write study.csv/.md/.png after
    every variant; returns the rows. ``targets``: the --target strings."""
    from forming.estimate import check_fits
    from forming.solver import run_scene

    out = Path(out or Path(scene["output"]["directory"]) / "study")
    keys = list(vary)
    combos = list(itertools.product(*(vary[k] for k in keys)))
    overrides = [[(k, v) for k, v in zip(keys, c)] for c in combos]
    variants = [scene.with_overrides(o) for o in overrides]   # validate all first
    targets = parse_targets(list(targets), vary, variants)
    if jobs < 1 or (comm.size > 1 and jobs > comm.size):
        raise SceneError([("--jobs", str(jobs), "a positive number of variants run at once" + (
            f", at most the study's {comm.size} MPI ranks (each variant runs on its own share of them)"
            if comm.size > 1 else ""))])
    for sc in variants:                        # and refuse any that cannot fit the memory
        check_fits(sc, comm=comm)
    n = len(variants)
    rows = [None] * n
    t_label = lambda i: ", ".join(f"{k}={v}" for k, v in zip(keys, combos[i]))  # noqa: E731

    def done(i, summary, how, code=None):
        rows[i] = _row(i, keys, combos[i], summary, code)
        if comm.rank == 0:      # the table first: when the line is printed, the files include the variant
            report(out, keys, [r for r in rows if r is not None], targets, variants)
            r = rows[i]
            progress(f"forming: study: variant {i + 1}/{n} ({t_label(i)}): {how}, {r['status']}"
                     + (f", {r['wall_s']:.3g} s" if summary else ""))

    todo = []
    for i, sc in enumerate(variants):
        s = complete_summary(out / f"variant{i}", sc)
        if s is not None:
            done(i, s, "already complete, not run again")
        else:
            todo.append(i)
    if jobs > 1 and comm.size > 1:
        _run_on_rank_groups(run_scene, out, todo, variants, jobs, quiet, comm, rows,
                            lambda i, s, code=None: _row(i, keys, combos[i], s, code),
                            lambda known: report(out, keys, known, targets, variants),
                            lambda i, r: progress(f"forming: study: variant {i + 1}/{n} ({t_label(i)}): run on "
                                                  f"{r['ranks']}, {r['status']}"
                                                  + (f", {r['wall_s']:.3g} s" if math.isfinite(r["wall_s"]) else "")))
    elif jobs == 1:
        for i in todo:
            r = run_scene(variants[i], out=out / f"variant{i}", quiet=quiet, comm=comm)
            done(i, _jsonable(r.summary), "run")
    else:
        _run_in_processes(out, todo, scene, overrides, variants, jobs, quiet, done)
    final = [r for r in rows if r is not None]
    if comm.rank == 0:
        report(out, keys, final, targets, variants)
    return final


def _run_in_processes(out, todo, scene, overrides, variants, jobs, quiet, done):
    """``--jobs N`` on one rank: each variant in its own 1-rank process, N at a time.

    Each child is the leader of its own session, as mpiexec makes each rank: where the
    kernel shares the CPU between sessions (Linux's autogroups, on by default on
    desktops), children of one session would share one session's share of a busy machine
    and run no faster side by side than in turn (measured: 84 and 93 s for two variants
    side by side, 86 and 89 s in turn). Being no longer in the terminal's process group,
    they do not see its Ctrl-C: the study terminates them when it is interrupted or
    terminated itself."""
    import signal
    import subprocess
    import time

    out.mkdir(parents=True, exist_ok=True)
    running = {}

    def on_term(signum, frame):
        raise KeyboardInterrupt

    import threading

    main = threading.current_thread() is threading.main_thread()     # signals: the main thread only
    previous = signal.signal(signal.SIGTERM, on_term) if main else None
    try:
        while todo or running:
            while todo and len(running) < jobs:
                i = todo.pop(0)
                log = open(out / f"variant{i}.log", "w")
                running[i] = (subprocess.Popen(_child_command(scene, overrides[i], out / f"variant{i}", quiet),
                                               stdout=log, stderr=subprocess.STDOUT, env=_child_env(),
                                               start_new_session=True), log)
            for i, (p, log) in list(running.items()):
                if p.poll() is not None:
                    log.close()
                    del running[i]
                    done(i, complete_summary(out / f"variant{i}", variants[i]), "run", p.returncode)
            if running:
                time.sleep(0.2)
    finally:
        for p, log in running.values():
            p.terminate()
        for p, log in running.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
            log.close()
        if main:
            signal.signal(signal.SIGTERM, previous)


def _groups(size, jobs):
    """The world ranks of each of ``jobs`` groups: contiguous blocks whose sizes differ by
    at most one (K ranks, N jobs: K // N or K // N + 1 ranks each)."""
    return [[r for r in range(size) if r * jobs // size == g] for g in range(jobs)]


def assign(costs, sizes):
    """Variants to rank groups (longest processing time first): each variant, the most
    expensive first, to the group whose load (cost / ranks) would end soonest; returns
    each group's variants (indices into ``costs``), in ascending order."""
    load = [0.0] * len(sizes)
    out = [[] for _ in sizes]
    for i in sorted(range(len(costs)), key=lambda i: (-costs[i], i)):
        g = min(range(len(sizes)), key=lambda g: (load[g] + costs[i] / sizes[g], g))
        load[g] += costs[i] / sizes[g]
        out[g].append(i)
    return [sorted(o) for o in out]


def _run_on_rank_groups(run_scene, out, todo, variants, jobs, quiet, comm, rows, make_row, write, say):
    """``--jobs N`` under MPI: the K ranks split into N groups (:func:`_groups`), each
    running its share of the variants (:func:`assign`, the cost estimated as dofs^1.5, the
    direct solver's growth) on its own communicator. After each variant the group's first
    rank rewrites the report from every summary.json then on disk (under a lock, so a later
    writer always knows at least as much) and prints the progress line; at the end every
    rank has every row."""
    import fcntl
    import traceback

    from forming.estimate import estimate

    groups = _groups(comm.size, jobs)
    color = next(g for g, ranks in enumerate(groups) if comm.rank in ranks)
    sub = comm.Split(color, comm.rank)
    costs = [float(estimate(variants[i]).dofs) ** 1.5 for i in todo]
    mine = [todo[k] for k in assign(costs, [len(g) for g in groups])[color]]
    ranks = (f"ranks {groups[color][0]}-{groups[color][-1]}" if len(groups[color]) > 1 else f"rank {groups[color][0]}")
    failed = {}
    out.mkdir(parents=True, exist_ok=True)
    for i in mine:
        try:
            run_scene(variants[i], out=out / f"variant{i}", quiet=quiet, comm=sub)
        except Exception:
            if sub.size > 1:      # the group's other ranks may wait in a collective: abort the study
                raise
            traceback.print_exc()
            failed[i] = 1
        if sub.rank == 0:
            with open(out / ".study.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                known = [_known_row(j, variants, out, make_row, failed) for j in range(len(variants))]
                write([r for r in known if r is not None])
            r = known[i]
            r["ranks"] = ranks
            say(i, r)
    sub.Free()
    for part in comm.allgather(failed):
        failed.update(part)
    for i in todo:
        rows[i] = _known_row(i, variants, out, make_row, failed) or make_row(i, None, 1)


def _known_row(i, variants, out, make_row, failed):
    s = complete_summary(out / f"variant{i}", variants[i])
    if s is not None:
        return make_row(i, s)
    return make_row(i, None, failed[i]) if i in failed else None


def _child(spec_json):
    """One variant in its own process (``--jobs``): exit code as ``forming run``."""
    import json

    import forming  # noqa: F401
    from forming.scene import Scene
    from forming.solver import run_scene

    spec = json.loads(spec_json)
    sc = Scene.from_dict(spec["raw"], spec["base"], [tuple(o) for o in spec["overrides"]],
                         source=Path(spec["source"]) if spec["source"] else None)
    r = run_scene(sc, out=Path(spec["out"]), quiet=spec["quiet"], comm=MPI.COMM_SELF)
    return r.exit_code


# --- the report ----------------------------------------------------------------------

def _is_off(v):
    return (not isinstance(v, bool) and isinstance(v, (int, float)) and v == 0) or v is False or \
        (isinstance(v, str) and v.lower() in OFF_VALUES)


def baseline(values):
    """A physical key's baseline: the value that switches the effect off, else the first."""
    return next((v for v in values if _is_off(v)), values[0])


def _differences(rows, keys, qcols):
    """Each row's {q}_diff and its reference (row index or None)."""
    dkeys = [k for k in keys if key_kind(k) == "discretisation"]
    pkeys = [k for k in keys if k not in dkeys]
    refs = []
    for r in rows:
        if dkeys:
            same = [j for j, o in enumerate(rows) if o.get("converged") is True
                    and all(repr(o[k]) == repr(r[k]) for k in pkeys)]
            ref = max(same, key=lambda j: (rows[j]["dofs"], rows[j]["steps"])) if same else None
        else:
            base = {k: repr(baseline(list(dict.fromkeys(o[k] for o in rows)))) for k in pkeys}
            ref = next((j for j, o in enumerate(rows) if all(repr(o[k]) == base[k] for k in pkeys)), None)
        refs.append(ref)
        for q in qcols:
            a = r.get(q, math.nan)
            b = rows[ref].get(q, math.nan) if ref is not None else math.nan
            r[f"{q}_diff"] = abs(a - b) / abs(b) if b else abs(a - b)
    return refs


def report(out, keys, rows, target_list, variants):
    """study.csv, study.md, study.png of the rows known so far (rank 0)."""
    out.mkdir(parents=True, exist_ok=True)
    qcols = []
    for r in rows:
        qcols += [c for c in r if is_quantity(c) and c not in qcols]
    refs = _differences(rows, keys, qcols)
    analyses = estimate(rows, keys, qcols, lambda r: variants[r["variant"]].data)
    best, rec = recommend(rows, target_list, analyses, keys)
    cols = ["variant", *keys, "dofs", "wall_s", "steps", "newton_iterations", "compile_s", "assembly_ms_per_iteration",
            "converged", *qcols,
            *[f"{q}_diff" for q in qcols], *[f"{q}_err" for q in qcols], "status"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([r.get(c, "") for c in cols])
    atomic_write_text(out / "study.csv", buf.getvalue())

    dkeys = [k for k in keys if key_kind(k) == "discretisation"]
    pkeys = [k for k in keys if k not in dkeys]
    lines = ["# Study: accuracy against cost", ""]
    for k in keys:
        lines.append(f"- `{k}`: " + ("discretisation key: a convergence study (error estimates)" if k in dkeys
                                     else "physical parameter: an effect study (the quantities against it)"))
    lines.append("")
    if dkeys and rows and len({r for r in refs if r is not None}) == 1 and refs[0] is not None:
        ref = refs[0]
        lines.append(f"Reference (most accurate) variant: {rows[ref]['variant']} "
                     f"({', '.join(f'{k} = {rows[ref][k]}' for k in keys)}).")
    lines.append("`_diff`: relative difference to " + (
        "the most accurate variant of the same physical parameters (most unknowns, then most steps)" if dkeys
        else "the baseline (the value that switches the effect off, else the first value)")
        + "; `_err`: estimated error (absolute, see below). The table gives each quantity as value ± "
        "estimated error; study.csv has every column.")
    # the table a person reads: the settings, the cost, each quantity with its estimated
    # error (study.csv has every column, the differences too)
    mcols = ["variant", *keys, "dofs", "wall_s", "steps", "newton_iterations", "status", *qcols]
    lines += ["", "| " + " | ".join(mcols) + " |", "|" + "---|" * len(mcols)]
    for r in rows:
        cells = [_cell(r.get(c, "")) for c in mcols[:-len(qcols) or None]]
        for q in qcols:
            v, e = r.get(q, math.nan), r.get(f"{q}_err", math.nan)
            cells.append(_cell(v) + (f" ± {e:.2g}" if math.isfinite(e) else ""))
        lines.append("| " + " | ".join(cells) + " |")
    if analyses:
        lines += ["", "## Error estimates", ""]
        for k, why in dict.fromkeys((a["key"], a["expected_why"]) for a in analyses if a.get("expected_why")):
            lines.append(f"Expected orders along `{k}`: {why}.")
        lines.append("")
        for a in analyses:
            seq = ", ".join(f"{v}: {_cell(f)}" for v, f in zip(a["values"], a["f"]))
            s = f"- {a['quantity']} along `{a['key']}` ({seq}): {a['status']}"
            if a["order"] is not None:
                s += f" {a['order']:g}" if a["status"].startswith("two") else f", observed order {a['order']:.3g}"
            if a.get("expected"):
                s += f" (expected {a['expected'][0]:g} to {a['expected'][1]:g})"
            if len(a["orders"]) > 1:
                s += "; orders coarse to fine " + ", ".join("-" if p is None else f"{p:.3g}" for p in a["orders"])
            s += f"; {'extrapolated' if a['status'] in ('extrapolated', 'two levels, assumed order') else 'best'}" \
                 f" value {_cell(a['value'])}"
            if a["status"].startswith(FLAGGED):
                s += f" (not in the asymptotic range: {_flag_reason(a)}; not extrapolated)"
            lines.append(s)
    if target_list:
        lines += ["", "## Recommendation", "", "Targets: " + ", ".join(
            f"{q} within {t * 100:g}%" if rel else f"{q} within {t:g}" for q, t, rel in target_list) + ".", rec]
    if pkeys:
        lines += ["", "## Physical parameters", ""]
        lines += _physical_lines(rows, keys, pkeys, qcols)
    atomic_write_text(out / "study.md", "\n".join(lines) + "\n")
    # a flagged sequence's "error" is a difference between levels of a quantity that does not
    # converge (a largest value at a corner) or is zero by symmetry up to noise: drawn beside
    # the extrapolated ones, its relative value (up to 1e2 for a 1e-6 mm probe) would hide them
    flagged = {a["quantity"] for a in analyses if a["status"].startswith(FLAGGED)}
    _plot(out, rows, keys, dkeys, pkeys, qcols, target_list, flagged)


def _flag_reason(a):
    """Why a sequence is not in the asymptotic range, in words."""
    if a["status"].startswith("not monotone"):
        return "the differences between levels change sign"
    if a["status"].startswith("off order"):
        return (f"its observed order is more than {ORDER_SLACK:g} outside the expected "
                f"{a['expected'][0]:g} to {a['expected'][1]:g}")
    if a["quantity"].startswith("max_"):
        return ("a largest value sits where the field is least regular (a clamp's corner, a kink, a contact's "
                "edge), where its value depends on how each mesh meets that place: it need not converge")
    return "the differences between levels grow"


def _cost(r):
    """A run's cost in words: wall time (of it the forms' compilation), Newton iterations,
    the assembly per iteration (summary.json's assembly_per_iteration_ms, its largest
    effects)."""
    s = f"{_cell(r['wall_s'])} s per run"
    if math.isfinite(r.get("compile_s", math.nan)):
        s += f" ({_cell(r['compile_s'])} s of it compiling forms)"
    s += f", {r['newton_iterations']} Newton iterations"
    if math.isfinite(r.get("assembly_ms_per_iteration", math.nan)):
        top = sorted(r["effects_ms"].items(), key=lambda kv: -kv[1])[:3]
        s += (f", {_cell(r['assembly_ms_per_iteration'])} ms of assembly per iteration ("
              + ", ".join(f"{k} {_cell(v)}" for k, v in top) + ")")
    return s


def _physical_lines(rows, keys, pkeys, qcols):
    """Each physical key: the cost of every run, each quantity against the parameter and,
    when the key's values include the one that switches the effect off, what the effect
    changes (each quantity) and costs (per run, per Newton iteration, its own terms)."""
    lines = []
    for k in pkeys:
        others = [o for o in keys if o != k]
        groups = {}
        for i, r in enumerate(rows):
            groups.setdefault(tuple(repr(r[o]) for o in others), []).append(i)
        for g, members in groups.items():
            where = "" if not others else " (" + ", ".join(f"{o} = {rows[members[0]][o]}" for o in others) + ")"
            ok = [i for i in members if rows[i]["converged"] is True]
            lines.append(f"- cost against `{k}`{where}: " + "; ".join(
                f"{rows[i][k]}: " + (_cost(rows[i]) if rows[i]["converged"] is True else rows[i]["status"])
                for i in members))
            for q in qcols:
                lines.append(f"- {q} against `{k}`{where}: "
                             + ", ".join(f"{rows[i][k]}: {_cell(rows[i].get(q, math.nan))}" for i in ok))
            off = [i for i in ok if _is_off(rows[i][k])]
            if not off:
                continue
            b = rows[off[0]]
            for i in ok:
                r = rows[i]
                if i == off[0]:
                    continue
                ch = "; ".join(f"{q} {_signed(r.get(q, math.nan) - b.get(q, math.nan))}"
                               + (f" ({_signed(100 * (r[q] - b[q]) / abs(b[q]))}%)" if _relative_ok(b.get(q), r.get(q))
                                  else "")
                               for q in qcols)
                net = lambda x: x["wall_s"] - x.get("compile_s", 0.0)  # noqa: E731
                ca, cb = r.get("assembly_ms_per_iteration", math.nan), b.get("assembly_ms_per_iteration", math.nan)
                own = {e: v for e, v in r.get("effects_ms", {}).items() if e not in b.get("effects_ms", {})}
                cost = (f"{_cell(r['wall_s'] / b['wall_s'])} times the wall time per run"
                        + (f" ({_cell(net(r) / net(b))} without compiling forms)" if "compile_s" in r else "")
                        + (f", {_cell(r['newton_iterations'] / b['newton_iterations'])} times the Newton iterations"
                           if b["newton_iterations"] else "")
                        + (f" and {_cell(ca / cb)} times the assembly per Newton iteration" if math.isfinite(ca / cb)
                           else ""))
                if own:
                    cost += " (its own terms: " + ", ".join(f"{e} {_cell(v)} ms" for e, v in own.items()) + \
                        f" of {_cell(ca)} ms)"
                lines.append(f"- the effect of `{k}` = {r[k]} (against {b[k]}, off){where}: {ch}; it costs {cost}")
    return lines


def _relative_ok(b, r):
    """A relative change is told when the baseline is not zero to round-off beside the
    change (a friction force of 5e-11 N without friction, 20 N with it: no percentage)."""
    return isinstance(b, (int, float)) and isinstance(r, (int, float)) and math.isfinite(b) and math.isfinite(r) \
        and abs(b) > NOISE_ABS and abs(b) >= 1e-3 * abs(r - b)


def _signed(v):
    return f"{v:+.4g}"


def _pareto(points):
    """Indices of the points (cost, error) that no other point beats in both."""
    return [i for i, (c, e) in enumerate(points)
            if not any((c2 <= c and e2 <= e) and (c2 < c or e2 < e) for c2, e2 in points)]


def _plot(out, rows, keys, dkeys, pkeys, qcols, target_list, flagged=()):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (1 if dkeys else 0) + (1 if pkeys else 0)
    fig, axes = plt.subplots(1, max(panels, 1), figsize=(6 * max(panels, 1), 4), squeeze=False)
    ax = axes[0][0]
    if dkeys:
        worst = []
        for q in qcols:
            vals = [r[q] for r in rows if math.isfinite(r.get(q, math.nan))]
            if not vals or max(vals) - min(vals) <= NOISE * max(abs(v) for v in vals) + NOISE_ABS:
                continue        # no variation beyond the solver's tolerance (a mirror plane's 1e-16 mm)
            if q in flagged:
                continue        # not in the asymptotic range: study.md says why
            pts = [(r["wall_s"], r[f"{q}_err"] / abs(r[q]) if r.get(q) else r[f"{q}_err"]) for r in rows]
            pts = [(c, e) for c, e in pts if math.isfinite(c) and math.isfinite(e) and e > 0]
            if pts:
                pts.sort()
                ax.loglog(*zip(*pts), "o", label=q, alpha=0.7)
        # the Pareto front of each variant's largest relative error over the targets' quantities
        # (without targets: the global ones, not the probes, some of which are zero by symmetry)
        front_q = [q for q, _, _ in target_list if q in qcols] or [q for q in qcols if not q.startswith("probe")]
        for r in rows:
            es = [r[f"{q}_err"] / abs(r[q]) if r.get(q) else r[f"{q}_err"] for q in front_q]
            es = [e for e in es if math.isfinite(e) and e > 0]
            if es and math.isfinite(r["wall_s"]):
                worst.append((r["wall_s"], max(es)))
        front = sorted(worst[i] for i in _pareto(worst))
        if front:
            ax.loglog(*zip(*front), "k-", lw=1.5, label="Pareto front (largest error of "
                      + ("the targets" if target_list else "the global quantities") + ")")
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel("estimated error (relative)")
        ax.set_title("discretisation: " + ", ".join(dkeys) + (
            f" ({len(flagged)} quantities not in the asymptotic range left out: study.md)" if flagged else ""),
            fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))   # beside the points, not on them
    if pkeys:
        ax = axes[0][panels - 1]
        k = pkeys[0]
        xs = [r[k] for r in rows]
        numeric = all(isinstance(x, (int, float)) for x in xs)
        xpos = [float(x) if numeric else j for j, x in enumerate(xs)]
        for q in qcols:
            ys = [r.get(q, math.nan) for r in rows]
            scale = max((abs(y) for y in ys if math.isfinite(y)), default=0) or 1.0
            ax.plot(xpos, [y / scale for y in ys], "o-" if numeric else "o", label=f"{q} / {scale:.3g}")
        for x, r in zip(xpos, rows):
            if math.isfinite(r["wall_s"]):
                ax.annotate(f"{r['wall_s']:.2g} s", (x, 1.0), fontsize=6, rotation=90)
        if not numeric:
            ax.set_xticks(xpos, [str(x) for x in xs])
        ax.set_xlabel(k)
        ax.set_ylabel("quantity / its largest value")
        ax.set_title("physical parameter (wall time of each run above)", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(out / "study.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


def _cell(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


if __name__ == "__main__":
    import sys

    sys.exit(_child(sys.argv[1]))
