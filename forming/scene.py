"""The scene: TOML loading, ``--set`` overrides and validation (SPEC.md "Scene file").

Every problem found is collected as ``(key, value, what is allowed)`` and reported at
once, before any mesh is made; :class:`SceneError` carries them and the command line
turns it into exit code 2. A validated :class:`Scene` holds the scene with every default
filled in (``scene.data``), so downstream modules never guess.
"""

from __future__ import annotations

import copy
import difflib
import math
import re
import tomllib
from pathlib import Path

from forming import materials

KINEMATICS = ("shell", "solid", "plane")
CELLS = {"shell": ("quadrilateral", "triangle"), "plane": ("quadrilateral", "triangle"),
         "solid": ("hexahedron", "tetrahedron")}
SHAPES = ("sphere", "hemisphere", "plane", "ring")
SHAPE_KEYS = {"sphere": ("radius", "center", "axis"), "hemisphere": ("radius", "center", "axis"),
              "plane": ("point", "normal"), "ring": ("point", "normal", "hole_radius", "fillet")}
CONTACT_METHODS = ("penalty", "augmented-lagrangian", "nitsche")
LINEAR_SOLVERS = ("mumps", "superlu_dist", "gamg")
LINE_SEARCHES = ("bt", "basic", "l2", "cp")
SIDES = ("x_min", "x_max", "y_min", "y_max", "top", "bottom")

TOP_KEYS = ("name", "blank", "material", "second_gradient", "tools", "contact", "boundary",
            "process", "solver", "output")
BLANK_KEYS = ("kinematics", "size", "thickness", "z", "symmetry", "mesh_size", "cell", "layers",
              "degree", "yarn_angles", "mesh_file")
SG_KEYS = ("alpha", "beta", "penalty", "method")
#: discretisations of W_II: the C0 interior penalty (forming.second_gradient) and the
#: micromorphic field for i12 (forming.micromorphic, plane blanks)
SG_METHODS = ("interior_penalty", "micromorphic")
TOOL_KEYS = ("name", "shape", "radius", "center", "axis", "point", "normal", "hole_radius",
             "fillet", "motion", "force")
CONTACT_KEYS = ("method", "stiffness", "friction", "tolerance", "max_updates", "regularization")
BOUNDARY_KEYS = ("where", "displacement", "picture_frame")
PROCESS_KEYS = ("steps", "max_cutbacks", "stabilization", "growth", "easy_iterations", "ramp_forces")
SOLVER_KEYS = ("linear", "rtol", "atol", "stol", "max_iterations", "line_search", "objective")
OUTPUT_KEYS = ("directory", "every", "images", "probes", "checkpoint_every", "wrinkle_length")


class SceneError(Exception):
    """Invalid scene: ``problems`` is a list of (key, value, what is allowed)."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("\n".join(self.lines()))

    def lines(self):
        return [f"{key}: {_show(value)}: {allowed}" for key, value, allowed in self.problems]


def _show(value):
    if value is _MISSING:
        return "missing"
    if isinstance(value, str):
        return repr(value)
    return str(value)


class _Missing:
    def __repr__(self):
        return "missing"


_MISSING = _Missing()


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class _Checker:
    """Collects problems; each check returns the value when it is valid, else None."""

    def __init__(self):
        self.problems = []

    def add(self, key, value, allowed):
        self.problems.append((key, value, allowed))
        return None

    def unknown_keys(self, table, allowed, prefix):
        for k in table:
            if k not in allowed:
                near = difflib.get_close_matches(k, allowed, n=1, cutoff=0.5)
                hint = f"did you mean '{near[0]}'?" if near else f"allowed keys: {', '.join(allowed)}"
                self.add(f"{prefix}{k}", table[k], f"unknown key; {hint}")

    def table(self, parent, key, prefix, required=False):
        v = parent.get(key, _MISSING)
        if v is _MISSING:
            if required:
                self.add(prefix + key, v, f"a [{prefix + key}] section is required")
            return None
        if not isinstance(v, dict):
            return self.add(prefix + key, v, "a table (section)")
        return v

    def number(self, t, key, prefix, default=_MISSING, lo=None, hi=None, lo_open=False, integer=False,
               what=None):
        v = t.get(key, default)
        name = prefix + key
        if v is _MISSING:
            return self.add(name, v, f"required: {what or 'a number'}")
        if v is None:
            return None
        if integer and (not isinstance(v, int) or isinstance(v, bool)):
            return self.add(name, v, what or "an integer")
        if not _is_number(v):
            return self.add(name, v, what or "a finite number")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            return self.add(name, v, what or (f"a number > {lo}" if lo_open else f"a number >= {lo}"))
        if hi is not None and v > hi:
            return self.add(name, v, what or f"a number <= {hi}")
        return v

    def positive(self, t, key, prefix, default=_MISSING, integer=False):
        return self.number(t, key, prefix, default, lo=0, lo_open=True, integer=integer,
                           what="a positive integer" if integer else "a positive number")

    def choice(self, t, key, prefix, choices, default=_MISSING):
        v = t.get(key, default)
        if v is _MISSING:
            return self.add(prefix + key, v, f"required: one of {', '.join(map(repr, choices))}")
        if v not in choices:
            near = difflib.get_close_matches(str(v), choices, n=1, cutoff=0.5) if isinstance(v, str) else []
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            return self.add(prefix + key, v, f"one of {', '.join(map(repr, choices))}{hint}")
        return v

    def boolean(self, t, key, prefix, default):
        v = t.get(key, default)
        if not isinstance(v, bool):
            return self.add(prefix + key, v, "true or false")
        return v

    def string(self, t, key, prefix, default=_MISSING):
        v = t.get(key, default)
        if v is _MISSING:
            return self.add(prefix + key, v, "required: a string")
        if not isinstance(v, str) or not v.strip():
            return self.add(prefix + key, v, "a non-empty string")
        return v

    def vector(self, t, key, prefix, n, default=_MISSING, free=False, nonzero=False, positive=False):
        v = t.get(key, default)
        name = prefix + key
        if v is _MISSING:
            return self.add(name, v, f"required: a list of {n} numbers")
        if v is None:
            return None
        ok = isinstance(v, list) and len(v) == n and all(
            _is_number(c) or (free and c == "free") for c in v)
        if not ok:
            extra = ' or "free"' if free else ""
            return self.add(name, v, f"a list of {n} numbers{extra}")
        nums = [c for c in v if c != "free"]
        if nonzero and math.sqrt(sum(c * c for c in nums)) == 0.0:
            return self.add(name, v, "a vector of non-zero length")
        if positive and any(c <= 0 for c in nums):
            return self.add(name, v, f"{n} positive numbers")
        return [float(c) if c != "free" else c for c in v]

    def number_or_pair(self, t, key, prefix, default=_MISSING, lo=0.0):
        v = t.get(key, default)
        name = prefix + key
        if v is _MISSING:
            return self.add(name, v, "required: a number >= 0 or a pair [warp, weft]")
        vals = v if isinstance(v, list) else [v]
        if not (1 <= len(vals) <= 2) or not all(_is_number(c) for c in vals) or (
                isinstance(v, list) and len(v) != 2):
            return self.add(name, v, "a number >= 0 or a pair [warp, weft] of numbers >= 0")
        if any(c < lo for c in vals):
            return self.add(name, v, f"numbers >= {lo}")
        return [float(vals[0]), float(vals[-1])]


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
    ck = _Checker()
    d = _drop_none(copy.deepcopy(raw))
    ck.unknown_keys(d, TOP_KEYS, "")
    out = {}
    name = d.get("name", "scene")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.\-]+", name):
        ck.add("name", name, "letters, digits, '_', '-' and '.' only")
        name = "scene"
    out["name"] = name

    blank = _validate_blank(ck, d, base_dir)
    out["blank"] = blank
    kind = blank.get("kinematics")
    out["material"] = _validate_material(ck, d, kind)
    out["second_gradient"] = _validate_second_gradient(ck, d, blank)
    out["tools"] = _validate_tools(ck, d, blank)
    out["contact"] = _validate_contact(ck, d, kind, out["tools"])
    out["boundary"] = _validate_boundary(ck, d, blank)
    out["process"] = _validate_process(ck, d)
    out["solver"] = _validate_solver(ck, d)
    out["output"] = _validate_output(ck, d, name, blank)
    _validate_consistency(ck, out)
    if ck.problems:
        raise SceneError(ck.problems)
    return out


def _validate_blank(ck, d, base_dir):
    t = ck.table(d, "blank", "", required=True)
    if t is None:
        return {}
    p = "blank."
    ck.unknown_keys(t, BLANK_KEYS, p)
    b = {}
    b["kinematics"] = kind = ck.choice(t, "kinematics", p, KINEMATICS)
    b["thickness"] = ck.positive(t, "thickness", p)
    b["z"] = ck.number(t, "z", p, 0.0)
    b["symmetry"] = ck.choice(t, "symmetry", p, ("full", "quarter"), "full")
    b["mesh_file"] = None
    if "mesh_file" in t:
        mf = ck.string(t, "mesh_file", p)
        if mf is not None:
            path = (base_dir / mf).resolve()
            if not path.is_file():
                ck.add(p + "mesh_file", mf, f"an existing gmsh .msh file (looked for {path})")
            elif path.suffix != ".msh":
                ck.add(p + "mesh_file", mf, "a gmsh .msh file")
            else:
                b["mesh_file"] = str(path)
    needs_square = "mesh_file" not in t
    b["size"] = ck.vector(t, "size", p, 2, positive=True) if needs_square or "size" in t else None
    b["mesh_size"] = ck.positive(t, "mesh_size", p) if needs_square or "mesh_size" in t else None
    if kind is not None:
        cells = CELLS[kind]
        b["cell"] = ck.choice(t, "cell", p, cells, cells[0])
    b["layers"] = ck.positive(t, "layers", p, 1, integer=True)
    b["degree"] = ck.number(t, "degree", p, 2, lo=1, hi=4, integer=True, what="an integer from 1 to 4")
    ya = ck.vector(t, "yarn_angles", p, 2, [0.0, 90.0])
    if ya is not None:
        diff = (ya[1] - ya[0]) % 180.0
        if min(diff, 180.0 - diff) < 1.0:
            ck.add(p + "yarn_angles", ya, "two yarn directions at least 1 degree apart (these are parallel)")
    b["yarn_angles"] = ya
    if b["size"] and b["mesh_size"] and b["mesh_size"] > min(b["size"]):
        ck.add(p + "mesh_size", b["mesh_size"], f"at most the blank's smallest side {min(b['size'])}")
    return b


def _validate_curve(ck, t, key, prefix, xname, yname):
    c = t.get(key, _MISSING)
    name = prefix + key
    if c is _MISSING:
        return ck.add(name, c, f"required: a table {{{xname} = [...], {yname} = [...]}}")
    if not isinstance(c, dict):
        return ck.add(name, c, f"a table {{{xname} = [...], {yname} = [...]}}")
    ck.unknown_keys(c, (xname, yname), name + ".")
    xs, ys = c.get(xname), c.get(yname)
    bad = False
    for k, arr in ((xname, xs), (yname, ys)):
        if not isinstance(arr, list) or not all(_is_number(v) for v in arr):
            ck.add(f"{name}.{k}", arr, "a list of numbers")
            bad = True
    if bad:
        return None
    if len(xs) != len(ys):
        return ck.add(name, {xname: len(xs), yname: len(ys)}, f"{xname} and {yname} of equal length")
    if len(xs) < 2:
        return ck.add(name + "." + xname, xs, "at least 2 points")
    if xs[0] != 0 or ys[0] != 0:
        return ck.add(name, [xs[0], ys[0]], f"a curve starting at {xname} = 0, {yname} = 0")
    if any(b <= a for a, b in zip(xs, xs[1:])):
        return ck.add(name + "." + xname, xs, "strictly increasing values")
    if any(b < a for a, b in zip(ys, ys[1:])) or ys[-1] <= 0:
        return ck.add(name + "." + yname, ys, "non-decreasing values, not all zero")
    return {xname: [float(v) for v in xs], yname: [float(v) for v in ys]}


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
    m = {"model": model}
    required = mod.REQUIRED[kind] if isinstance(mod.REQUIRED, dict) else mod.REQUIRED
    defaults = getattr(mod, "DEFAULTS", {})
    for key, what in mod.PARAMETERS.items():
        if key not in t and key not in required:
            if key in defaults:
                m[key] = copy.deepcopy(defaults[key])
            continue
        if what == "number":
            m[key] = ck.number(t, key, p)
        elif what == "positive":
            m[key] = ck.positive(t, key, p)
        elif what == "nonnegative":
            m[key] = ck.number(t, key, p, lo=0.0, what="a number >= 0")
        elif what == "fraction":
            m[key] = ck.number(t, key, p, lo=0.0, hi=1.0, lo_open=True, what="a number in (0, 1]")
        elif what.startswith("curve:"):
            xname, yname = what.split(":")[1].split(",")
            m[key] = _validate_curve(ck, t, key, p, xname, yname)
        else:
            raise AssertionError(f"unknown parameter kind {what}")
    if not any(v is None for v in m.values()):
        for key, value, allowed in mod.check(m, kind):
            ck.add(key, value, allowed)
    return m


def _validate_second_gradient(ck, d, blank):
    t = ck.table(d, "second_gradient", "")
    if t is None:
        return None
    p = "second_gradient."
    ck.unknown_keys(t, SG_KEYS, p)
    alpha = ck.number_or_pair(t, "alpha", p)
    beta = ck.number_or_pair(t, "beta", p, t.get("alpha", _MISSING)) if "beta" in t else alpha
    method = ck.choice(t, "method", p, SG_METHODS, "interior_penalty")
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


def _validate_tools(ck, d, blank):
    raw = d.get("tools", [])
    if not isinstance(raw, list) or not all(isinstance(e, dict) for e in raw):
        ck.add("tools", raw, "a list of [[tools]] tables")
        return []
    tools = []
    seen = set()
    for i, t in enumerate(raw):
        name = t.get("name")
        p = f"tools.{name}." if isinstance(name, str) and name else f"tools[{i}]."
        entry = {"name": ck.string(t, "name", p)}
        if entry["name"] is not None:
            if entry["name"] in seen:
                ck.add(p + "name", entry["name"], "a name used by one tool only")
            seen.add(entry["name"])
        shape = ck.choice(t, "shape", p, SHAPES)
        entry["shape"] = shape
        allowed = ("name", "shape", "motion", "force") + (SHAPE_KEYS[shape] if shape else TOOL_KEYS[2:9])
        ck.unknown_keys(t, allowed, p)
        if shape in ("sphere", "hemisphere"):
            entry["radius"] = ck.positive(t, "radius", p)
            entry["center"] = ck.vector(t, "center", p, 3)
        if shape in ("sphere", "hemisphere"):
            entry["axis"] = ck.vector(t, "axis", p, 3, [0.0, 0.0, -1.0], nonzero=True)
        if shape in ("plane", "ring"):
            entry["point"] = ck.vector(t, "point", p, 3)
            entry["normal"] = ck.vector(t, "normal", p, 3, nonzero=True)
        if shape == "ring":
            entry["hole_radius"] = ck.positive(t, "hole_radius", p)
            entry["fillet"] = ck.number(t, "fillet", p, 0.0, lo=0.0, what="a number >= 0")
        has_m, has_f = "motion" in t, "force" in t
        if has_m and has_f:
            ck.add(p + "motion", t["motion"], "either motion or force on one tool, not both")
        # neither motion nor force: a fixed tool (SPEC's die)
        entry["motion"] = ck.vector(t, "motion", p, 3) if has_m else None
        entry["force"] = ck.positive(t, "force", p) if has_f else None
        if has_f and shape not in ("plane", "ring", None):
            ck.add(p + "force", t["force"], "force control on a 'plane' or 'ring' tool (pushed along its normal, towards the blank)")
        tools.append(entry)
    return tools


def _validate_contact(ck, d, kind, tools):
    t = ck.table(d, "contact", "")
    if kind == "plane" and tools:
        ck.add("tools", [e["name"] for e in tools], "no tools on a 'plane' blank (in-plane lab tests)")
    if t is None:
        if tools and kind != "plane":
            ck.add("contact", _MISSING, "a [contact] section (method, stiffness) when [[tools]] are present")
        return None
    p = "contact."
    ck.unknown_keys(t, CONTACT_KEYS, p)
    c = {"method": ck.choice(t, "method", p, CONTACT_METHODS, "penalty"),
         "stiffness": ck.positive(t, "stiffness", p, 1000.0),
         "friction": ck.number(t, "friction", p, lo=0.0, what="a Coulomb coefficient >= 0") if "friction" in t else None,
         "tolerance": ck.positive(t, "tolerance", p) if "tolerance" in t else None,
         "max_updates": ck.positive(t, "max_updates", p, 20, integer=True),
         "regularization": ck.positive(t, "regularization", p) if "regularization" in t else None}
    if c["method"] == "nitsche" and kind == "shell":
        ck.add(p + "method", "nitsche", "'penalty' or 'augmented-lagrangian' for shells (Nitsche is for solids)")
    if not tools:
        ck.add("contact", t, "[contact] needs at least one [[tools]] entry")
    return c


def _validate_boundary(ck, d, blank):
    raw = d.get("boundary", [])
    if not isinstance(raw, list) or not all(isinstance(e, dict) for e in raw):
        ck.add("boundary", raw, "a list of [[boundary]] tables")
        return []
    out = []
    for i, t in enumerate(raw):
        p = f"boundary[{i}]."
        ck.unknown_keys(t, BOUNDARY_KEYS, p)
        where = ck.string(t, "where", p)
        if "picture_frame" in t:
            # the hinged frame of the picture-frame test imposed on the blank's perimeter
            frame = ck.number(t, "picture_frame", p, lo=0.0, hi=85.0, lo_open=True,
                              what="the frame's final shear angle in degrees, in (0, 85]")
            if "displacement" in t:
                ck.add(p + "displacement", t["displacement"], "either displacement or picture_frame, not both")
            if where not in (None, "perimeter"):
                ck.add(p + "where", where, "'perimeter' with picture_frame (the frame holds every edge)")
            size = blank.get("size")
            if blank.get("symmetry") != "full" or blank.get("mesh_file") or not size or size[0] != size[1]:
                ck.add(p + "picture_frame", t["picture_frame"],
                       "a full, generated, square blank (symmetry = 'full', size = [L, L])")
            out.append({"where": where, "displacement": None, "picture_frame": frame})
            continue
        disp = ck.vector(t, "displacement", p, 3, free=True)
        if disp is not None and blank.get("kinematics") == "plane" and disp[2] not in (0.0, "free"):
            ck.add(p + "displacement", disp, "z component 0 or \"free\" for a plane blank")
        if disp is not None and all(c == "free" for c in disp):
            ck.add(p + "displacement", disp, "at least one prescribed component")
        out.append({"where": where, "displacement": disp, "picture_frame": None})
    wheres = [b["where"] for b in out]
    for w in set(wheres):
        if w is not None and wheres.count(w) > 1:
            ck.add("boundary", w, "one [[boundary]] entry per boundary (merge the components)")
    return out


def _validate_process(ck, d):
    t = ck.table(d, "process", "") or {}
    p = "process."
    ck.unknown_keys(t, PROCESS_KEYS, p)
    return {"steps": ck.positive(t, "steps", p, 20, integer=True),
            "max_cutbacks": ck.number(t, "max_cutbacks", p, 10, lo=0, integer=True, what="an integer >= 0"),
            "stabilization": ck.number(t, "stabilization", p, lo=0.0, what="a number >= 0")
            if "stabilization" in t else None,
            "growth": ck.number(t, "growth", p, 1.5, lo=1.0, hi=4.0, what="a step growth factor in [1, 4]"),
            "easy_iterations": ck.positive(t, "easy_iterations", p, 6, integer=True),
            # false: force-controlled tools push with their full force from the first
            # increment (the holder closes before the punch moves), instead of ramping
            "ramp_forces": ck.boolean(t, "ramp_forces", p, True)}


def _validate_solver(ck, d):
    t = ck.table(d, "solver", "") or {}
    p = "solver."
    ck.unknown_keys(t, SOLVER_KEYS, p)
    return {"linear": ck.choice(t, "linear", p, LINEAR_SOLVERS, "mumps"),
            "rtol": ck.number(t, "rtol", p, 1e-8, lo=0.0, hi=1.0, lo_open=True, what="a number in (0, 1)"),
            "atol": ck.number(t, "atol", p, 1e-10, lo=0.0, lo_open=True, what="a positive number"),
            "stol": ck.number(t, "stol", p, 1e-12, lo=0.0, what="a number >= 0"),
            "max_iterations": ck.positive(t, "max_iterations", p, 25, integer=True),
            "line_search": ck.choice(t, "line_search", p, LINE_SEARCHES, "bt"),
            "objective": ck.choice(t, "objective", p, ("auto", "energy", "residual"), "auto")}


def _validate_output(ck, d, name, blank):
    t = ck.table(d, "output", "") or {}
    p = "output."
    ck.unknown_keys(t, OUTPUT_KEYS, p)
    o = {"directory": ck.string(t, "directory", p, _default_directory(name)),
         "every": ck.positive(t, "every", p, 1, integer=True),
         "images": ck.boolean(t, "images", p, True),
         "checkpoint_every": ck.number(t, "checkpoint_every", p, 10, lo=0, integer=True,
                                       what="an integer >= 0 (0: no checkpoints)"),
         # mm; None: the blank's larger side / 20 (forming.results.WrinkleGauge)
         "wrinkle_length": ck.number(t, "wrinkle_length", p, None, lo=0.0, lo_open=True,
                                     what="a length > 0 (mm): waves shorter than it are wrinkles")}
    probes = t.get("probes", [])
    ok = isinstance(probes, list) and all(
        isinstance(q, list) and len(q) in (2, 3) and all(_is_number(c) for c in q) for q in probes)
    if not ok:
        ck.add(p + "probes", probes, "a list of points [x, y] or [x, y, z] (reference coordinates, mm)")
        probes = []
    o["probes"] = [[float(c) for c in q] + [0.0] * (3 - len(q)) for q in probes]
    size = blank.get("size")
    if size and not blank.get("mesh_file"):
        hx, hy = size[0] / 2, size[1] / 2
        x0 = 0.0 if blank.get("symmetry") == "quarter" else -hx
        y0 = 0.0 if blank.get("symmetry") == "quarter" else -hy
        solid = blank.get("kinematics") == "solid" and _is_number(blank.get("thickness")) \
            and _is_number(blank.get("z", 0.0))
        z0 = float(blank.get("z", 0.0)) if solid else 0.0
        z1 = z0 + float(blank["thickness"]) if solid else 0.0
        for k, q in enumerate(o["probes"]):
            if not (x0 - 1e-9 <= q[0] <= hx + 1e-9 and y0 - 1e-9 <= q[1] <= hy + 1e-9):
                ck.add(f"{p}probes[{k}]", q, f"a point of the blank x in [{x0:g}, {hx:g}], y in [{y0:g}, {hy:g}]")
            elif solid and not (z0 - 1e-9 <= q[2] <= z1 + 1e-9):
                ck.add(f"{p}probes[{k}]", q, f"a point of the solid blank: z in [{z0:g}, {z1:g}] "
                                              "(blank.z to blank.z + blank.thickness)")
    return o


def _validate_consistency(ck, s):
    blank = s["blank"]
    if blank.get("symmetry") == "quarter":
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
    kind = blank.get("kinematics")
    names = set(SIDES) if kind == "solid" else set(SIDES[:4])
    if blank.get("mesh_file"):
        dim, names = _mesh_info(blank["mesh_file"])
        want = 3 if kind == "solid" else 2
        if kind is not None and dim != want:
            ck.add("blank.mesh_file", blank["mesh_file"],
                   f"a {want}D mesh for a '{kind}' blank (this one is {dim}D)")
        if blank.get("symmetry") == "quarter" and not {"x_min", "y_min"} <= names:
            ck.add("blank.symmetry", "quarter", "a mesh_file with the physical groups x_min (x = 0) and "
                   "y_min (y = 0) for its mirror planes, or symmetry = 'full'")
    if not blank.get("mesh_file") or set(SIDES[:4]) <= names:
        names.add("perimeter")
    bad_mesh = any(k == "blank.mesh_file" for k, _, _ in ck.problems)
    for i, b in enumerate(s["boundary"]):
        if bad_mesh:
            break
        if b["where"] is not None and b["where"] not in names:
            near = difflib.get_close_matches(b["where"], sorted(names), n=1, cutoff=0.5)
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            ck.add(f"boundary[{i}].where", b["where"], f"one of {', '.join(sorted(names))}{hint}")
    if (kind == "shell" and s["material"].get("bending") and blank.get("degree") == 1
            and s["second_gradient"] is None):
        ck.add("blank.degree", 1, "2 or more with material.bending (the shell bending is a C0 interior "
               "penalty: it needs second derivatives inside the cells)")
    if (s["second_gradient"] or {}).get("method") == "micromorphic" and s["solver"].get("linear") == "gamg":
        ck.add("solver.linear", "gamg", "'mumps' or 'superlu_dist' with second_gradient.method = "
               "'micromorphic' (GAMG's near-null space is the displacement's alone)")
    if s["material"].get("model") == "svk-orthotropic" and blank.get("yarn_angles"):
        a, b = blank["yarn_angles"]
        if abs(((b - a) % 180.0) - 90.0) > 1e-9:
            ck.add("blank.yarn_angles", blank["yarn_angles"], "orthogonal yarns for 'svk-orthotropic'")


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
            raw = tomllib.loads(path.read_text())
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
