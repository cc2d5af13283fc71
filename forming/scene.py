"""The scene: TOML loading, ``--set`` overrides and validation (SPEC.md "Scene file").

Every problem found is collected as ``(key, value, what is allowed)`` and reported at
once, before any mesh is made; :class:`SceneError` carries them and the command line
turns it into exit code 2. A validated :class:`Scene` holds the scene with every default
filled in (``scene.data``), so downstream modules never guess.

What each key may hold is declared next to what uses it (forming.schema has the
machinery): a material's parameters in its module (forming.materials), a tool shape's in
its class (forming.tools), a contact method's in its term (forming.contact); the sections
that belong to no model below. This module keeps the loading, the unknown keys and the
rules that join several sections. The tools' and contact's declarations are read only
when a scene has tools (importing those modules costs DOLFINx: about 0.1 s).
"""

from __future__ import annotations

import copy
import re
import tomllib
from pathlib import Path

from forming import materials
from forming.schema import MISSING, Checker, Key, SceneError, check_keys, is_number, suggestion

__all__ = ["Scene", "SceneError", "parse_override", "apply_override", "validate"]

KINEMATICS = ("shell", "solid", "plane")
CELLS = {"shell": ("quadrilateral", "triangle"), "plane": ("quadrilateral", "triangle"),
         "solid": ("hexahedron", "tetrahedron")}
LINEAR_SOLVERS = ("mumps", "superlu_dist", "gamg")
BENDING_JACOBIAN = ("increment", "iteration")
LINE_SEARCHES = ("bt", "basic", "l2", "cp")
SIDES = ("x_min", "x_max", "y_min", "y_max", "top", "bottom")
#: discretisations of W_II: the C0 interior penalty (forming.second_gradient) and the
#: micromorphic field for i12 (forming.micromorphic, plane blanks)
SG_METHODS = ("interior_penalty", "micromorphic")

TOP_KEYS = ("name", "blank", "material", "second_gradient", "tools", "contact", "boundary",
            "process", "solver", "output")

BLANK = {
    "kinematics": Key("choice", choices=KINEMATICS, doc="shell, solid or plane (in-plane membrane)"),
    "size": Key("vector", n=2, positive=True, unit="mm", doc="the full blank [Lx, Ly], centred on the origin"),
    "thickness": Key("positive", unit="mm"),
    "z": Key("number", 0.0, unit="mm", doc="height of the bottom face"),
    "symmetry": Key("choice", "full", choices=("full", "quarter")),
    "mesh_size": Key("positive", unit="mm"),
    "cell": Key("choice", choices=tuple(dict.fromkeys(sum(CELLS.values(), ()))),
                doc="by kinematics: CELLS, the first the default"),
    "layers": Key("positive", 1, integer=True, doc="solid: cells through the thickness"),
    "degree": Key("number", 2, lo=1, hi=4, integer=True, what="an integer from 1 to 4",
                  doc="Lagrange degree of the displacement"),
    "yarn_angles": Key("vector", [0.0, 90.0], n=2, unit="deg", doc="warp and weft directions from x"),
    "mesh_file": Key("string", None, doc="a gmsh .msh file, relative to the scene file"),
    "outline": Key("string", None, doc="a closed polyline (CSV x,y or DXF, e.g. forming export --trim's flat "
                                       "pattern), relative to the scene file: the blank cut to it (forming.blank)"),
    # the blank's weight (forming.weight): its mass per unit area of the flat blank, pulled
    # along -z by standard gravity; absent: no weight, nothing compiled
    "areal_mass": Key("number", None, lo=0.0, lo_open=True, unit="kg/m^2",
                      what="a mass per unit area > 0 (kg/m^2), e.g. 0.6 for a glass fabric"),
}
SECOND_GRADIENT = {
    "alpha": Key("pair", unit="N (solids), N mm (shells, plane)", doc="[a1, a2]: i12 gradients"),
    "beta": Key("pair", doc="[b1, b2]: i13, i23 gradients (solids), curvatures (shells); default alpha"),
    "penalty": Key("number", doc="eta of the interior penalty (default 10), or of the micromorphic field"),
    "method": Key("choice", "interior_penalty", choices=SG_METHODS),
}
BOUNDARY = {
    "where": Key("string", doc="a side (SIDES), 'perimeter', or a mesh file's physical group"),
    "displacement": Key("vector", n=3, free=True, unit="mm", doc='[ux, uy, uz], "free" for a free component'),
    # the hinged frame of the picture-frame test imposed on the blank's perimeter
    "picture_frame": Key("number", lo=0.0, hi=85.0, lo_open=True, unit="deg",
                         what="the frame's final shear angle in degrees, in (0, 85]"),
}
PROCESS = {
    "steps": Key("positive", 20, integer=True),
    "max_cutbacks": Key("number", 10, lo=0, integer=True, what="an integer >= 0"),
    "stabilization": Key("number", None, lo=0.0, what="a number >= 0"),
    # the normal contact damping's factor c (forming.problem.ContactDampingTerm): a viscous
    # pressure c K (dtau0/dtau) (g - g_prev) against the change of the gap to a fixed tool,
    # where the blank is held between it and another tool
    "contact_damping": Key("number", None, lo=0.0, what="a number >= 0"),
    # the largest stabilization_ratio the contact damping may reach (none: 0.02): its factor
    # falls from contact_damping at half of it to 0 at it (forming.solver.increments)
    "damping_limit": Key("number", None, lo=0.0, lo_open=True, what="a number > 0 (a ratio of energies)"),
    "growth": Key("number", 1.5, lo=1.0, hi=4.0, what="a step growth factor in [1, 4]"),
    "easy_iterations": Key("positive", 6, integer=True),
    # false: force-controlled tools push with their full force from the first
    # increment (the holder closes before the punch moves), instead of ramping
    "ramp_forces": Key("bool", True),
}
SOLVER = {
    "linear": Key("choice", "mumps", choices=LINEAR_SOLVERS),
    "rtol": Key("number", 1e-8, lo=0.0, hi=1.0, lo_open=True, what="a number in (0, 1)"),
    "atol": Key("number", 1e-10, lo=0.0, lo_open=True, what="a positive number"),
    "stol": Key("number", 1e-12, lo=0.0, what="a number >= 0"),
    "max_iterations": Key("positive", 25, integer=True),
    "line_search": Key("choice", "bt", choices=LINE_SEARCHES),
    "objective": Key("choice", "auto", choices=("auto", "energy", "residual")),
    # mm; a Newton step whose largest nodal |du| is below it is taken whole, without the
    # line search (forming.solver.newton.FullStep); 0: the line search judges every step
    "full_step": Key("number", 0.0, lo=0.0, unit="mm", what="a length >= 0 (mm)"),
    # "increment": the bending's (second gradient's) Jacobian is assembled at each
    # increment's first Newton iteration and held for the others (forming.solver.newton
    # HELD_EFFECTS; the residual stays exact); "iteration": at every Newton iteration
    "bending_jacobian": Key("choice", "increment", choices=BENDING_JACOBIAN),
}
OUTPUT = {
    "directory": Key("string", doc="default results/<name>"),
    "every": Key("positive", 1, integer=True),
    "images": Key("bool", True),
    "probes": Key("points", doc="points [x, y] or [x, y, z] of the reference blank"),
    "checkpoint_every": Key("number", 10, lo=0, integer=True, what="an integer >= 0 (0: no checkpoints)"),
    # mm; None: the blank's larger side / 20 (forming.results.WrinkleGauge)
    "wrinkle_length": Key("number", None, lo=0.0, lo_open=True, unit="mm",
                          what="a length > 0 (mm): waves shorter than it are wrinkles"),
}
#: [process] keys left out of the validated scene when not named (summary.json's scene of
#: a run without them is unchanged)
OPTIONAL_PROCESS_KEYS = ("contact_damping", "damping_limit")
BLANK_KEYS, SG_KEYS, BOUNDARY_KEYS = tuple(BLANK), tuple(SECOND_GRADIENT), tuple(BOUNDARY)
PROCESS_KEYS, SOLVER_KEYS, OUTPUT_KEYS = tuple(PROCESS), tuple(SOLVER), tuple(OUTPUT)


def _some(keys, *names):
    return {k: keys[k] for k in names}


# ------------------------------------------------------------------------------------
# overrides


def parse_override(text: str):
    """'a.b.c=VALUE' -> (['a','b','c'], value); VALUE is TOML, or a bare word taken as a string."""
    if "=" not in text:
        raise SceneError([("--set", text, "KEY=VALUE with a dotted KEY, e.g. blank.mesh_size=2")])
    key, raw = text.split("=", 1)
    key, raw = key.strip(), raw.strip()
    parts = key.split(".")
    if not key or any(not p or not re.fullmatch(r"[A-Za-z0-9_\-]+", p) for p in parts):
        raise SceneError([("--set", text, "KEY=VALUE with a dotted KEY of names, e.g. blank.mesh_size=2")])
    if raw == "":
        raise SceneError([("--set", text, "a value after '=' (TOML: a number, a list, true/false, a string)")])
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-./]*", raw):
            value = raw
        else:
            raise SceneError([("--set " + key, raw, "a TOML value: a number, a list like [0,0,-50], "
                               "true/false or a string")]) from None
    return parts, value


def apply_override(data: dict, parts, value, text, top=True):
    """Set data[parts] = value; [[tools]] entries by their name, [[boundary]] by their where."""
    node = data
    path = []
    for i, p in enumerate(parts[:-1]):
        path.append(p)
        nxt = node.get(p) if isinstance(node, dict) else None
        if isinstance(nxt, list) and top and i == 0 and p in ("tools", "boundary"):
            label = "name" if p == "tools" else "where"
            if i + 1 >= len(parts) - 1:
                raise SceneError([("--set", text, f"{p}.<{label}>.KEY=VALUE")])
            ident = parts[i + 1]
            match = [e for e in nxt if isinstance(e, dict) and e.get(label) == ident]
            if not match:
                names = [str(e.get(label)) for e in nxt if isinstance(e, dict)]
                raise SceneError([("--set " + ".".join(parts), ident,
                                   f"the {label} of a [[{p}]] entry: {', '.join(names) or 'none defined'}")])
            return apply_override(match[0], parts[i + 2:], value, text, top=False)
        if nxt is None:
            if p in ("tools", "boundary"):
                raise SceneError([("--set " + ".".join(parts), p, f"the scene defines no [[{p}]]")])
            nxt = node[p] = {}
        if not isinstance(nxt, dict):
            raise SceneError([("--set " + ".".join(parts), ".".join(path), "a section to set a key in")])
        node = nxt
    node[parts[-1]] = value


# ------------------------------------------------------------------------------------
# validation


def _drop_none(node):
    """The scene without None values: None is an absent key (TOML has no null)."""
    if isinstance(node, dict):
        return {k: _drop_none(v) for k, v in node.items() if v is not None}
    if isinstance(node, list):
        return [_drop_none(v) for v in node]
    return node


def _default_directory(name):
    return f"results/{name}"


def validate(raw: dict, base_dir: Path) -> dict:
    """Return the scene with every default filled in, or raise SceneError with all problems."""
    ck = Checker()
    d = _drop_none(copy.deepcopy(raw))
    ck.unknown_keys(d, TOP_KEYS, "")
    name = d.get("name", "scene")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.\-]+", name):
        ck.add("name", name, "letters, digits, '_', '-' and '.' only")
        name = "scene"
    out = {"name": name, "blank": _validate_blank(ck, d, base_dir)}
    blank = out["blank"]
    kind = blank.get("kinematics")
    out["material"] = _validate_material(ck, d, kind)
    out["second_gradient"] = _validate_second_gradient(ck, d, blank)
    out["tools"] = _validate_tools(ck, d)
    out["contact"] = _validate_contact(ck, d, kind, out["tools"])
    out["boundary"] = _validate_boundary(ck, d, blank)
    out["process"] = check_keys(ck, ck.table(d, "process", "") or {}, PROCESS, "process.", unknown=True)
    for key in OPTIONAL_PROCESS_KEYS:         # absent unless named: a scene without them is as before
        if out["process"].get(key) is None:
            out["process"].pop(key, None)
    out["solver"] = check_keys(ck, ck.table(d, "solver", "") or {}, SOLVER, "solver.", unknown=True)
    out["output"] = _validate_output(ck, d, name, blank)
    _validate_consistency(ck, out)
    _tool_files(ck, out, base_dir)
    if ck.problems:
        raise SceneError(ck.problems)
    return out


def _validate_blank(ck, d, base_dir):
    t = ck.table(d, "blank", "", required=True)
    if t is None:
        return {}
    p = "blank."
    ck.unknown_keys(t, BLANK_KEYS, p)
    b = check_keys(ck, t, _some(BLANK, "kinematics", "thickness", "z", "symmetry"), p)
    b["mesh_file"] = _mesh_file(ck, t, base_dir)
    from forming.blank import validate_outline

    b["outline"] = validate_outline(ck, t, base_dir, b)
    generated = "mesh_file" not in t            # a generated blank needs its outline and size
    for key in ("size", "mesh_size"):
        if key == "size" and b["outline"] and key not in t:
            b[key] = b.pop("_outline_size")
            continue
        b[key] = BLANK[key].check(ck, t, key, p) if generated or key in t else None
    b.pop("_outline_size", None)
    kind = b["kinematics"]
    if kind is not None:
        b["cell"] = ck.choice(t, "cell", p, CELLS[kind], CELLS[kind][0])
    b.update(check_keys(ck, t, _some(BLANK, "layers", "degree", "yarn_angles"), p))
    if "areal_mass" in t:                     # absent unless named: a scene without it is as before
        b["areal_mass"] = BLANK["areal_mass"].check(ck, t, "areal_mass", p)
        if kind == "plane" and b["areal_mass"] is not None:
            ck.add(p + "areal_mass", b["areal_mass"], "only with kinematics \"shell\" or \"solid\" (a plane "
                   "membrane has no out-of-plane motion for its weight to act on)")
    ya = b["yarn_angles"]
    if ya is not None:
        diff = (ya[1] - ya[0]) % 180.0
        if min(diff, 180.0 - diff) < 1.0:
            ck.add(p + "yarn_angles", ya, "two yarn directions at least 1 degree apart (these are parallel)")
    if b["size"] and b["mesh_size"] and b["mesh_size"] > min(b["size"]):
        ck.add(p + "mesh_size", b["mesh_size"], f"at most the blank's smallest side {min(b['size'])}")
    return b


#: what every gmsh .msh file (ASCII or binary, format 2 or 4) starts with
MSH_HEADER = b"$MeshFormat"


def _mesh_file(ck, t, base_dir):
    """The resolved path of ``blank.mesh_file`` when it is a gmsh mesh file, else None."""
    if "mesh_file" not in t:
        return None
    key, mf = "blank.mesh_file", ck.string(t, "mesh_file", "blank.")
    if mf is None:
        return None
    path = (base_dir / mf).resolve()
    if not path.is_file():
        return ck.add(key, mf, f"an existing gmsh .msh file (looked for {path})")
    if path.suffix != ".msh":
        return ck.add(key, mf, "a gmsh .msh file")
    try:
        with open(path, "rb") as f:
            head = f.read(64).lstrip()
    except OSError as err:
        return ck.add(key, mf, f"a readable gmsh .msh file ({err.strerror})")
    if not head.startswith(MSH_HEADER):
        return ck.add(key, mf, f"a gmsh .msh file ({path} does not start with $MeshFormat: not a gmsh mesh)")
    return str(path)


def _validate_material(ck, d, kind):
    t = ck.table(d, "material", "", required=True)
    if t is None:
        return {}
    p = "material."
    model = ck.choice(t, "model", p, tuple(materials.MODELS) or ("svk-orthotropic",))
    if model is None or kind is None:
        return {"model": model}
    mod = materials.MODELS[model]
    ck.unknown_keys(t, ("model",) + tuple(mod.PARAMETERS), p)
    required = mod.REQUIRED[kind] if isinstance(mod.REQUIRED, dict) else mod.REQUIRED
    defaults = getattr(mod, "DEFAULTS", {})
    m = {"model": model}
    for key, spec in mod.PARAMETERS.items():
        if key in t or key in required:
            m[key] = Key.of(spec).check(ck, t, key, p, MISSING)
        elif key in defaults:
            m[key] = copy.deepcopy(defaults[key])
    if not any(v is None for v in m.values()):
        ck.problems.extend(mod.check(m, kind))
    return m


def _validate_second_gradient(ck, d, blank):
    t = ck.table(d, "second_gradient", "")
    if t is None:
        return None
    p = "second_gradient."
    ck.unknown_keys(t, SG_KEYS, p)
    alpha = SECOND_GRADIENT["alpha"].check(ck, t, "alpha", p)
    beta = SECOND_GRADIENT["beta"].check(ck, t, "beta", p, t.get("alpha", MISSING)) if "beta" in t else alpha
    method = SECOND_GRADIENT["method"].check(ck, t, "method", p)
    deg = blank.get("degree")
    if method == "micromorphic":
        from forming.micromorphic import DEFAULT_PENALTY, KINDS

        kind = blank.get("kinematics")
        if kind is not None and kind not in KINDS:
            ck.add(p + "method", method, f"'interior_penalty' for {kind} kinematics (the micromorphic "
                   f"field is for {', '.join(KINDS)} blanks)")
        pen = ck.positive(t, "penalty", p, DEFAULT_PENALTY)
        return {"alpha": alpha, "beta": beta, "penalty": pen, "method": method}
    min_pen = 2.0 * max(deg or 2, 2) * (max(deg or 2, 2) - 1) / 4.0 + 0.5
    pen = ck.number(t, "penalty", p, 10.0, lo=min_pen,
                    what=f"a number >= {min_pen:g} (smaller interior penalties are not stable)")
    if deg == 1:
        ck.add("blank.degree", 1, "2 or more with [second_gradient] (its C0 interior penalty needs "
               "second derivatives inside the cells; or method = 'micromorphic' for plane blanks)")
    return {"alpha": alpha, "beta": beta, "penalty": pen, "method": method}


def _validate_tools(ck, d):
    raw = d.get("tools", [])
    if not isinstance(raw, list) or not all(isinstance(e, dict) for e in raw):
        ck.add("tools", raw, "a list of [[tools]] tables")
        return []
    if not raw:
        return []
    from forming.tools import TOOL_SHAPES, Tool

    seen = set()
    return [_validate_tool(ck, t, i, seen, TOOL_SHAPES, Tool.DRIVE_KEYS) for i, t in enumerate(raw)]


def _validate_tool(ck, t, i, seen, shapes, drive):
    """One [[tools]] entry: its name, its shape's keys (the shape class's ``KEYS``), and
    its drive (``Tool.DRIVE_KEYS``: motion, force or neither, a fixed tool)."""
    name = t.get("name")
    p = f"tools.{name}." if isinstance(name, str) and name else f"tools[{i}]."
    entry = {"name": ck.string(t, "name", p)}
    if entry["name"] is not None:
        if entry["name"] in seen:
            ck.add(p + "name", entry["name"], "a name used by one tool only")
        seen.add(entry["name"])
    entry["shape"] = shape = ck.choice(t, "shape", p, tuple(shapes))
    cls = shapes.get(shape)
    own = cls.KEYS if cls else {k: v for c in shapes.values() for k, v in c.KEYS.items()}
    ck.unknown_keys(t, ("name", "shape") + tuple(drive) + tuple(own), p)
    if cls is not None:
        entry.update(check_keys(ck, t, cls.KEYS, p))
    if "motion" in t and "force" in t:
        ck.add(p + "motion", t["motion"], "either motion or force on one tool, not both")
    entry.update(check_keys(ck, t, drive, p))
    if "force" in t and cls is not None and not cls.force_control:
        pushed = " or ".join(repr(s) for s, c in shapes.items() if c.force_control)
        ck.add(p + "force", t["force"],
               f"force control on a {pushed} tool (pushed along its normal, towards the blank)")
    return entry


def _validate_contact(ck, d, kind, tools):
    t = ck.table(d, "contact", "")
    if kind == "plane" and tools:
        ck.add("tools", [e["name"] for e in tools], "no tools on a 'plane' blank (in-plane lab tests)")
    if t is None:
        if tools and kind != "plane":
            ck.add("contact", MISSING, "a [contact] section (method, stiffness) when [[tools]] are present")
        return None
    from forming.contact import METHODS

    p = "contact."
    keys = {k: v for cls in METHODS.values() for k, v in cls.KEYS.items()}
    ck.unknown_keys(t, ("method",) + tuple(keys), p)
    c = {"method": ck.choice(t, "method", p, tuple(METHODS), "penalty")}
    c.update(check_keys(ck, t, keys, p))      # every method's keys: a --set may switch methods
    cls = METHODS.get(c["method"])
    if cls is not None and kind in {k for m in METHODS.values() for k in m.kinematics} \
            and kind not in cls.kinematics:
        ok = " or ".join(repr(m) for m, other in METHODS.items() if kind in other.kinematics)
        ck.add(p + "method", c["method"], f"{ok} for {kind}s ({c['method'].capitalize()} is for "
               f"{' and '.join(k + 's' for k in cls.kinematics)})")
    if not tools:
        ck.add("contact", t, "[contact] needs at least one [[tools]] entry")
    return c


def _validate_boundary(ck, d, blank):
    raw = d.get("boundary", [])
    if not isinstance(raw, list) or not all(isinstance(e, dict) for e in raw):
        ck.add("boundary", raw, "a list of [[boundary]] tables")
        return []
    out = [_boundary_entry(ck, t, f"boundary[{i}].", blank) for i, t in enumerate(raw)]
    wheres = [b["where"] for b in out]
    for w in set(wheres):
        if w is not None and wheres.count(w) > 1:
            ck.add("boundary", w, "one [[boundary]] entry per boundary (merge the components)")
    return out


def _boundary_entry(ck, t, p, blank):
    ck.unknown_keys(t, BOUNDARY_KEYS, p)
    where = BOUNDARY["where"].check(ck, t, "where", p)
    if "picture_frame" in t:
        frame = BOUNDARY["picture_frame"].check(ck, t, "picture_frame", p)
        if "displacement" in t:
            ck.add(p + "displacement", t["displacement"], "either displacement or picture_frame, not both")
        if where not in (None, "perimeter"):
            ck.add(p + "where", where, "'perimeter' with picture_frame (the frame holds every edge)")
        size = blank.get("size")
        if blank.get("symmetry") != "full" or blank.get("mesh_file") or not size or size[0] != size[1]:
            ck.add(p + "picture_frame", t["picture_frame"],
                   "a full, generated, square blank (symmetry = 'full', size = [L, L])")
        return {"where": where, "displacement": None, "picture_frame": frame}
    disp = BOUNDARY["displacement"].check(ck, t, "displacement", p)
    if disp is not None and blank.get("kinematics") == "plane" and disp[2] not in (0.0, "free"):
        ck.add(p + "displacement", disp, "z component 0 or \"free\" for a plane blank")
    if disp is not None and all(c == "free" for c in disp):
        ck.add(p + "displacement", disp, "at least one prescribed component")
    return {"where": where, "displacement": disp, "picture_frame": None}


def _validate_output(ck, d, name, blank):
    t = ck.table(d, "output", "") or {}
    p = "output."
    ck.unknown_keys(t, OUTPUT_KEYS, p)
    keys = {k: v for k, v in OUTPUT.items() if k != "probes"}
    o = check_keys(ck, t, keys, p, defaults={"directory": _default_directory(name)})
    probes = t.get("probes", [])
    ok = isinstance(probes, list) and all(
        isinstance(q, list) and len(q) in (2, 3) and all(is_number(c) for c in q) for q in probes)
    if not ok:
        ck.add(p + "probes", probes, "a list of points [x, y] or [x, y, z] (reference coordinates, mm)")
        probes = []
    o["probes"] = [[float(c) for c in q] + [0.0] * (3 - len(q)) for q in probes]
    _probes_in_blank(ck, o["probes"], blank)
    return o


def _probes_in_blank(ck, probes, blank):
    """Probes of a generated blank lie in it (a mesh file's are checked on its mesh)."""
    size = blank.get("size")
    if not size or blank.get("mesh_file"):
        return
    hx, hy = size[0] / 2, size[1] / 2
    x0 = 0.0 if blank.get("symmetry") == "quarter" else -hx
    y0 = 0.0 if blank.get("symmetry") == "quarter" else -hy
    solid = blank.get("kinematics") == "solid" and is_number(blank.get("thickness")) \
        and is_number(blank.get("z", 0.0))
    z0 = float(blank.get("z", 0.0)) if solid else 0.0
    z1 = z0 + float(blank["thickness"]) if solid else 0.0
    for k, q in enumerate(probes):
        if not (x0 - 1e-9 <= q[0] <= hx + 1e-9 and y0 - 1e-9 <= q[1] <= hy + 1e-9):
            ck.add(f"output.probes[{k}]", q, f"a point of the blank x in [{x0:g}, {hx:g}], y in [{y0:g}, {hy:g}]")
        elif solid and not (z0 - 1e-9 <= q[2] <= z1 + 1e-9):
            ck.add(f"output.probes[{k}]", q, f"a point of the solid blank: z in [{z0:g}, {z1:g}] "
                                              "(blank.z to blank.z + blank.thickness)")


# ------------------------------------------------------------------------------------
# the rules that join several sections


def _validate_consistency(ck, s):
    blank = s["blank"]
    if blank.get("symmetry") == "quarter":
        _quarter_rules(ck, s)
    _boundary_names(ck, s)
    kind = blank.get("kinematics")
    if (kind == "shell" and s["material"].get("bending") and blank.get("degree") == 1
            and s["second_gradient"] is None):
        ck.add("blank.degree", 1, "2 or more with material.bending (the shell bending is a C0 interior "
               "penalty: it needs second derivatives inside the cells)")
    if (s["second_gradient"] or {}).get("method") == "micromorphic" and s["solver"].get("linear") == "gamg":
        ck.add("solver.linear", "gamg", "'mumps' or 'superlu_dist' with second_gradient.method = "
               "'micromorphic' (GAMG's near-null space is the displacement's alone)")
    _contact_damping_rules(ck, s)
    if s["material"].get("model") == "svk-orthotropic" and blank.get("yarn_angles"):
        a, b = blank["yarn_angles"]
        if abs(((b - a) % 180.0) - 90.0) > 1e-9:
            ck.add("blank.yarn_angles", blank["yarn_angles"], "orthogonal yarns for 'svk-orthotropic'")


def _contact_damping_rules(ck, s):
    """``process.contact_damping`` damps the blank held between a fixed analytic tool (no
    motion, no force: a die) and another tool (forming.problem.ContactDampingTerm)."""
    c = s["process"].get("contact_damping")
    if not c:                     # 0: off, as absent (a scene that sets it may switch it off anywhere)
        return
    tools = [t for t in s["tools"] if t.get("shape") != "mesh"]
    fixed = [t for t in tools if t.get("force") is None and not any(t.get("motion") or [])]
    if not fixed or len(tools) < 2:
        ck.add("process.contact_damping", c, "a scene with a fixed tool (no motion, no force, not a mesh: a die) "
               f"and another tool (a holder) for the blank to be held between; this one has {len(fixed)} fixed "
               f"and {len(tools)} analytic tool(s)")


def _tool_files(ck, s, base_dir):
    """Tools read from files (``shape = "mesh"``) resolve and check them against the blank
    (forming.tools.check_mesh_tool)."""
    if not any(t.get("shape") == "mesh" for t in s["tools"]):
        return
    from forming.tools import check_mesh_tool

    for t in s["tools"]:
        if t.get("shape") == "mesh":
            check_mesh_tool(ck, t, s, base_dir)


def _quarter_rules(ck, s):
    """A quarter blank: tools on the axis, moving along z; no boundary on a mirror plane."""
    for t in s["tools"]:
        origin = t.get("center") or t.get("point")
        if origin and (abs(origin[0]) > 1e-9 or abs(origin[1]) > 1e-9):
            ck.add(f"tools.{t['name']}", origin, "a tool centred on the axis x = y = 0 in a quarter blank")
        direction = t.get("axis") or t.get("normal")
        if direction and (abs(direction[0]) > 1e-9 or abs(direction[1]) > 1e-9):
            ck.add(f"tools.{t['name']}", direction, "an axis or normal along z in a quarter blank")
        if t.get("motion") and (abs(t["motion"][0]) > 1e-9 or abs(t["motion"][1]) > 1e-9):
            ck.add(f"tools.{t['name']}.motion", t["motion"], "a motion along z in a quarter blank")
    for i, b in enumerate(s["boundary"]):
        if b["where"] in ("x_min", "y_min", "perimeter"):
            ck.add(f"boundary[{i}].where", b["where"],
                   "not a mirror plane of a quarter blank (x_min, y_min are x = 0, y = 0; "
                   "perimeter contains them)")


def _boundary_names(ck, s):
    """Every [[boundary]] where names a side of the generated blank or a facet group of
    the mesh file (whose dimension must match the kinematics)."""
    blank = s["blank"]
    kind = blank.get("kinematics")
    names = set(SIDES) if kind == "solid" else set(SIDES[:4])
    if blank.get("outline"):                    # forming.blank.build_outline_model's groups
        names = {"outline", "x_min", "y_min"} if blank.get("symmetry") == "quarter" else {"outline"}
    if blank.get("mesh_file"):
        try:
            dim, names = _mesh_info(blank["mesh_file"])
        except Exception as err:            # gmsh's own message: a syntax error, a bad element
            return ck.add("blank.mesh_file", blank["mesh_file"], f"a gmsh mesh that gmsh can read ({err})")
        want = 3 if kind == "solid" else 2
        if kind is not None and dim != want:
            ck.add("blank.mesh_file", blank["mesh_file"], f"a {want}D mesh for a '{kind}' blank (this one is {dim}D)")
        if blank.get("symmetry") == "quarter" and not {"x_min", "y_min"} <= names:
            ck.add("blank.symmetry", "quarter", "a mesh_file with the physical groups x_min (x = 0) and "
                   "y_min (y = 0) for its mirror planes, or symmetry = 'full'")
    if (not blank.get("mesh_file") and not blank.get("outline")) or set(SIDES[:4]) <= names:
        names.add("perimeter")
    if any(k == "blank.mesh_file" for k, _, _ in ck.problems):
        return None
    for i, b in enumerate(s["boundary"]):
        if b["where"] is not None and b["where"] not in names:
            hint = suggestion(b["where"], sorted(names), " (did you mean '{}'?)")
            ck.add(f"boundary[{i}].where", b["where"], f"one of {', '.join(sorted(names))}{hint}")
    return None


def _mesh_info(path):
    """(dimension of the cells, names of the facet physical groups) of a .msh file, read
    without meshing: only groups of dimension - 1 are boundaries."""
    from forming.gmsh_session import gmsh_session

    with gmsh_session() as gmsh:
        gmsh.open(path)
        dim = gmsh.model.getDimension()
        names = {gmsh.model.getPhysicalName(d, tag) for d, tag in gmsh.model.getPhysicalGroups(dim - 1)}
    return dim, {n for n in names if n}


# ------------------------------------------------------------------------------------


class Scene:
    """A validated scene. ``data`` holds every key with its default; ``source`` the file."""

    def __init__(self, data: dict, source: Path | None = None, raw: dict | None = None):
        self.data = data
        self.source = source
        self.raw = raw

    @classmethod
    def from_dict(cls, raw: dict, base_dir=".", overrides=None, source=None) -> "Scene":
        raw = copy.deepcopy(raw)
        items = overrides.items() if isinstance(overrides, dict) else (overrides or [])
        problems = []
        for item in items:
            try:
                if isinstance(item, str):
                    parts, value = parse_override(item)
                    text = item
                else:
                    key, value = item
                    parts, text = key.split("."), f"{key}={value}"
                apply_override(raw, parts, value, text)
            except SceneError as err:
                problems += err.problems
        if problems:
            raise SceneError(problems)
        return cls(validate(raw, Path(base_dir)), source, raw)

    @classmethod
    def load(cls, path, overrides=None) -> "Scene":
        path = Path(path)
        if not path.is_file():
            raise SceneError([("SCENE", str(path), "an existing TOML scene file")])
        try:
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
        except UnicodeDecodeError as err:
            raise SceneError([("SCENE", str(path), f"a TOML text file in UTF-8 (byte {err.start} is "
                                                   f"{err.object[err.start:err.start + 1]!r}: not text)")]) from None
        except OSError as err:
            raise SceneError([("SCENE", str(path), f"a readable TOML scene file ({err.strerror})")]) from None
        except tomllib.TOMLDecodeError as err:
            raise SceneError([("SCENE", str(path), f"valid TOML ({err})")]) from None
        return cls.from_dict(raw, path.parent, overrides, source=path)

    def __getitem__(self, key):
        return self.data[key]

    @property
    def name(self):
        return self.data["name"]

    @property
    def kinematics(self):
        return self.data["blank"]["kinematics"]

    @property
    def needs_interior_facets(self) -> bool:
        """Interior-facet integrals: the second gradient by interior penalty, or a fabric's
        shell bending."""
        from forming.second_gradient import term_coefficients

        mat = self.data["material"]
        sg = self.data["second_gradient"]
        by_facets = sg is not None and sg["method"] != "micromorphic" and any(
            c > 0 for c in term_coefficients(self.kinematics, sg["alpha"], sg["beta"]).values())
        return by_facets or bool(self.kinematics == "shell" and mat.get("bending"))

    def with_overrides(self, overrides) -> "Scene":
        base = self.source.parent if self.source else Path(".")
        return Scene.from_dict(self.raw, base, overrides, self.source)
