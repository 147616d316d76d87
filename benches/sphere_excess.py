#!/usr/bin/env python3
"""Exact lattice-point excess and coverage of the levels of a sphere-tree over a voxel object.

    python benches/sphere_excess.py VOL TREE [--threshold T] [--sph-obj MESH.obj] [--open] [--json]
    python benches/sphere_excess.py --selftest

The object is `value > T` (default 0) of the .vol (Version 2 or 3), voxel (x, y, z) with its
centre at the lattice point (x, y, z) (voxel-index space, x fastest in the file). For each level
of the tree below the root, with the level's spheres taken as CLOSED balls |q - c| <= r
(`--open`: |q - c| < r):

- spheres: the number of spheres with r > 0 (the toolkit marks unused nodes with r < 0);
- union: the number of integer lattice points q of the WHOLE lattice (not only of the input
  grid) inside the union of the level's spheres;
- excess: union points that are not object voxels, also in percent of the object voxel count;
- missed: object voxels outside the union (a tree that bounds the object has 0).

The count is exact for the double values of the centres and radii as read: every sphere's
lattice bounding box is tested with numpy in float64, and points whose squared distance is
within 1e-9 * max(r^2, 1) of r^2 are decided again in rational arithmetic (fractions.Fraction).
Note for hdma leaves, whose radius is sqrt(r2) rounded to a double: the closed test counts the
shell |q - c|^2 = r2 only where the double sqrt(r2) happens to be >= the true root, so hdma's
own discrete open balls (`grid`/`r2`) are not what this counts; run with `--open` too to see
the difference.

Tree formats, detected by extension:
- `.json`: an hdma tree, top-level `levels` (root first), each with `spheres`, each sphere with
  `center` [x, y, z] and `radius` (already in voxel-index space).
- `.sph`: the spheretree toolkit's file: line 1 `levels branch`, then one line per node of the
  complete `branch`-ary tree in breadth-first order, `x y z r occupancy [aux...]`, r < 0 for
  unused nodes, then free text (options, evaluation). makeTreeMedial scales the surface into a
  box of half-size 1000 centred on the mesh's bounding-box centre (Surface::fitIntoBox) and
  saves the spheres with the scale undone but NOT the translation; `--sph-obj MESH.obj` (the
  mesh given to the toolkit) supplies that centre, computed in float32 as the toolkit does, and
  adds it back.
"""

import argparse
import json
import math
import os
import sys
from fractions import Fraction

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def load_object(path, threshold=0):
    """The object as a bool array shaped (Z, Y, X); reuses peers.load_binary."""
    from peers import load_binary

    return load_binary(path, threshold).astype(bool)


# ---- trees ---------------------------------------------------------------------------------


def obj_bbox_centre(obj_path):
    """(pMax + pMin) / 2 of the OBJ's vertices, in float32 like the toolkit (loadOBJ reads the
    coordinates with sscanf %f, Surface::fitIntoBox computes the centre in float)."""
    import numpy as np

    lo = np.full(3, np.inf, dtype=np.float32)
    hi = np.full(3, -np.inf, dtype=np.float32)
    rows = []
    with open(obj_path) as f:
        for line in f:
            s = line.lstrip(" \t")
            if s[:2] in ("v ", "V "):
                rows.append(s[2:].split()[:3])
                if len(rows) >= 65536:
                    a = np.array(rows, dtype=np.float32)
                    lo, hi = np.minimum(lo, a.min(0)), np.maximum(hi, a.max(0))
                    rows = []
    if rows:
        a = np.array(rows, dtype=np.float32)
        lo, hi = np.minimum(lo, a.min(0)), np.maximum(hi, a.max(0))
    two = np.float32(2.0)
    return [float((hi[i] + lo[i]) / two) for i in range(3)]


def load_sph(path, offset=(0.0, 0.0, 0.0)):
    """Levels (root first) of a toolkit .sph as lists of (centre (x, y, z), radius), all nodes
    kept (r <= 0 included; level_stats drops them). `offset` is added to every centre."""
    with open(path) as f:
        first = f.readline().split()
        levels, branch = int(first[0]), int(first[1])
        out = []
        for lev in range(levels):
            nodes = []
            for _ in range(branch**lev):
                v = f.readline().split()
                if len(v) < 5:
                    raise SystemExit(f"{path}: short node line at level {lev}: {v}")
                c = (float(v[0]) + offset[0], float(v[1]) + offset[1], float(v[2]) + offset[2])
                nodes.append((c, float(v[3])))
            out.append(nodes)
    return out, branch


def load_hdma(path):
    """Levels (root first) of an hdma tree JSON as lists of (centre, radius)."""
    with open(path) as f:
        tree = json.load(f)
    out = []
    for level in tree["levels"]:
        nodes = []
        for s in level["spheres"]:
            c = [float(v) for v in s["center"]]
            if len(c) != 3:
                raise SystemExit(f"{path}: only 3-D trees are supported (centre {c})")
            nodes.append((tuple(c), float(s["radius"])))
        out.append(nodes)
    return out


def load_tree(path, sph_obj=None):
    if path.endswith(".sph"):
        offset = obj_bbox_centre(sph_obj) if sph_obj else (0.0, 0.0, 0.0)
        levels, _ = load_sph(path, offset)
        return levels
    return load_hdma(path)


# ---- the counter ---------------------------------------------------------------------------


def _inside_exact(q, c, r, open_ball):
    d2 = sum((Fraction(int(qi)) - Fraction(ci)) ** 2 for qi, ci in zip(q, c))
    r2 = Fraction(r) ** 2
    return d2 < r2 if open_ball else d2 <= r2


def union_mask(spheres, open_ball=False):
    """Boolean array (Z, Y, X) of the lattice points in the union of the balls, and its lower
    corner (x0, y0, z0). `spheres`: iterable of ((x, y, z), r) with r > 0."""
    import numpy as np

    spheres = [(c, r) for c, r in spheres if r > 0]
    if not spheres:
        return np.zeros((0, 0, 0), dtype=bool), (0, 0, 0)
    lo = [min(math.floor(c[i] - r) for c, r in spheres) - 1 for i in range(3)]
    hi = [max(math.ceil(c[i] + r) for c, r in spheres) + 1 for i in range(3)]
    shape = (hi[2] - lo[2] + 1, hi[1] - lo[1] + 1, hi[0] - lo[0] + 1)
    mask = np.zeros(shape, dtype=bool)
    for c, r in spheres:
        a = [math.floor(c[i] - r) - 1 for i in range(3)]
        b = [math.ceil(c[i] + r) + 1 for i in range(3)]
        ax = [np.arange(a[i], b[i] + 1, dtype=np.int64) for i in range(3)]
        d = [(ax[i].astype(np.float64) - c[i]) ** 2 for i in range(3)]
        d2 = d[2][:, None, None] + d[1][None, :, None] + d[0][None, None, :]
        r2 = r * r
        eps = 1e-9 * max(r2, 1.0)
        inside = d2 < r2 - eps
        near = np.abs(d2 - r2) <= eps
        if near.any():
            for kz, ky, kx in np.argwhere(near):
                q = (ax[0][kx], ax[1][ky], ax[2][kz])
                if _inside_exact(q, c, r, open_ball):
                    inside[kz, ky, kx] = True
        sub = mask[
            a[2] - lo[2] : b[2] - lo[2] + 1,
            a[1] - lo[1] : b[1] - lo[1] + 1,
            a[0] - lo[0] : b[0] - lo[0] + 1,
        ]
        sub |= inside
    return mask, (lo[0], lo[1], lo[2])


def level_stats(obj, spheres, open_ball=False):
    """Counts for one level. `obj`: bool array (Z, Y, X), voxel (x, y, z) at obj[z, y, x]."""
    import numpy as np

    n_obj = int(obj.sum())
    used = [(c, r) for c, r in spheres if r > 0]
    mask, (x0, y0, z0) = union_mask(used, open_ball)
    union = int(mask.sum())
    covered = 0
    if mask.size:
        Z, Y, X = obj.shape
        gz0, gy0, gx0 = max(z0, 0), max(y0, 0), max(x0, 0)
        gz1 = min(z0 + mask.shape[0], Z)
        gy1 = min(y0 + mask.shape[1], Y)
        gx1 = min(x0 + mask.shape[2], X)
        if gz0 < gz1 and gy0 < gy1 and gx0 < gx1:
            m = mask[gz0 - z0 : gz1 - z0, gy0 - y0 : gy1 - y0, gx0 - x0 : gx1 - x0]
            covered = int(np.count_nonzero(m & obj[gz0:gz1, gy0:gy1, gx0:gx1]))
    excess = union - covered
    missed = n_obj - covered
    return {
        "spheres": len(used),
        "union_points": union,
        "excess_points": excess,
        "excess_pct": 100.0 * excess / n_obj if n_obj else None,
        "missed_voxels": missed,
        "missed_pct": 100.0 * missed / n_obj if n_obj else None,
        "object_voxels": n_obj,
    }


def tree_stats(obj, levels, open_ball=False):
    """Stats of every level below the root (level 1 = the root's children)."""
    out = []
    for k, spheres in enumerate(levels):
        if k == 0:
            continue
        s = level_stats(obj, spheres, open_ball)
        s["level"] = k
        s["capacity"] = len(spheres)
        out.append(s)
    return out


# ---- self-test -----------------------------------------------------------------------------


def selftest():
    import tempfile

    import numpy as np

    def count(spheres, open_ball=False):
        m, _ = union_mask(spheres, open_ball)
        return int(m.sum())

    checks = []

    def check(name, got, want):
        checks.append((name, got, want))
        print(f"  {'ok ' if got == want else 'BAD'} {name}: {got} (want {want})")

    o = (0.0, 0.0, 0.0)
    check("r=1 at origin, closed", count([(o, 1.0)]), 7)
    check("r=1 at origin, open", count([(o, 1.0)], True), 1)
    check("r=2 at origin, closed (1+6+12+8+6)", count([(o, 2.0)]), 33)
    check("r=2 at origin, open", count([(o, 2.0)], True), 27)
    check("r=0.99 at origin", count([(o, 0.99)]), 1)
    # The double nearest sqrt(3) is below sqrt(3): the 8 corners at distance sqrt(3) are out;
    # the next double up is above it: they are in. Only exact arithmetic tells these apart.
    r3 = math.sqrt(3.0)
    assert Fraction(r3) ** 2 < 3
    check("r=double(sqrt 3), closed", count([(o, r3)]), 19)
    check("r=nextafter(sqrt 3), closed", count([(o, math.nextafter(r3, 4.0))]), 27)
    check("r=0.9 at (0.5,0.5,0.5)", count([((0.5, 0.5, 0.5), 0.9)]), 8)
    check("two overlapping r=1 at 0 and (1,0,0)", count([(o, 1.0), ((1.0, 0.0, 0.0), 1.0)]), 12)
    check("r<=0 ignored", count([(o, -1.0), (o, 0.0)]), 0)

    # Object inside a grid; union partly outside the grid.
    full = np.ones((3, 3, 3), dtype=bool)
    s = level_stats(full, [((1.0, 1.0, 1.0), 2.0)])
    check("3^3 full, r=2 at centre: union", s["union_points"], 33)
    check("3^3 full, r=2 at centre: excess", s["excess_points"], 6)
    check("3^3 full, r=2 at centre: missed", s["missed_voxels"], 0)
    s = level_stats(full, [((1.0, 1.0, 1.0), 1.0)])
    check("3^3 full, r=1 at centre: missed", s["missed_voxels"], 20)
    one = np.zeros((1, 1, 1), dtype=bool)
    one[0, 0, 0] = True
    s = level_stats(one, [(o, 1.0)])
    check("one voxel, r=1: excess (6 outside the grid)", s["excess_points"], 6)
    # Axis order: object voxel at x=2, y=0, z=0 lives at obj[0, 0, 2].
    line = np.zeros((1, 1, 3), dtype=bool)
    line[0, 0, 2] = True
    s = level_stats(line, [((2.0, 0.0, 0.0), 0.5)])
    check("axis order (x fastest): covered", s["missed_voxels"], 0)
    check("axis order (x fastest): excess", s["excess_points"], 0)

    # Brute force on random cases.
    rng = np.random.default_rng(1)
    for t in range(30):
        dims = rng.integers(1, 8, size=3)  # X, Y, Z
        obj = rng.random((dims[2], dims[1], dims[0])) < 0.4
        sph = []
        for _ in range(int(rng.integers(1, 6))):
            c = tuple(float(v) for v in rng.uniform(-3, 10, size=3))
            if t % 3 == 0:
                c = tuple(float(round(v)) for v in c)
            elif t % 3 == 1:
                c = tuple(round(v * 2) / 2 for v in c)  # half-integer centres  # integer centres: many exact ties
            r = float(rng.uniform(0.1, 4)) if t % 3 == 2 else math.sqrt(int(rng.integers(1, 20)) / (1 if t % 3 == 0 else 4))
            sph.append((c, r))
        open_ball = bool(t % 2)
        lo = [math.floor(min(c[i] - r for c, r in sph)) - 2 for i in range(3)]
        hi = [math.ceil(max(c[i] + r for c, r in sph)) + 2 for i in range(3)]
        union = set()
        for x in range(lo[0], hi[0] + 1):
            for y in range(lo[1], hi[1] + 1):
                for z in range(lo[2], hi[2] + 1):
                    if any(_inside_exact((x, y, z), c, r, open_ball) for c, r in sph):
                        union.add((x, y, z))
        covered = sum(
            1
            for (x, y, z) in union
            if 0 <= x < dims[0] and 0 <= y < dims[1] and 0 <= z < dims[2] and obj[z, y, x]
        )
        s = level_stats(obj, sph, open_ball)
        got = (s["union_points"], s["excess_points"], s["missed_voxels"])
        want = (len(union), len(union) - covered, int(obj.sum()) - covered)
        if got != want:
            check(f"brute force case {t}", got, want)
        else:
            checks.append((f"brute force case {t}", got, want))
    nbad = sum(1 for c in checks if c[0].startswith("brute") and c[1] != c[2])
    print(f"  {'ok ' if not nbad else 'BAD'} 30 random cases against brute force ({nbad} differ)")

    # File formats.
    with tempfile.TemporaryDirectory() as d:
        sph = os.path.join(d, "t.sph")
        with open(sph, "w") as f:
            f.write("2 2\n0 0 0 5 1\n1 0 0 1 1\n0 0 0 -1 1 0 0 0 -1 -1\n\n\noptions...\n")
        objf = os.path.join(d, "t.obj")
        with open(objf, "w") as f:
            f.write("v 0 0 0\nv 4 2 2\nv 4 0 2\nf 1//1 2//2 3//3\n")
        levels, branch = load_sph(sph, obj_bbox_centre(objf))
        check("sph: branch", branch, 2)
        check("sph: levels", len(levels), 2)
        check("sph: offset applied", levels[1][0][0], (3.0, 1.0, 1.0))
        one = np.ones((1, 1, 1), dtype=bool)
        st = tree_stats(one, levels)
        check("sph: level-1 spheres (r>0 only)", st[0]["spheres"], 1)
        check("sph: level-1 union", st[0]["union_points"], 7)
        hj = os.path.join(d, "t.json")
        with open(hj, "w") as f:
            json.dump(
                {
                    "levels": [
                        {"spheres": [{"center": [0, 0, 0], "radius": 9.0}]},
                        {"spheres": [{"center": [0, 0, 0], "radius": 1.0, "parent": 0}]},
                    ]
                },
                f,
            )
        st = tree_stats(one, load_tree(hj))
        check("hdma json: union", st[0]["union_points"], 7)
        check("hdma json: excess %", st[0]["excess_pct"], 600.0)
        check("hdma json: missed", st[0]["missed_voxels"], 0)

    bad = [c for c in checks if c[1] != c[2]]
    print(f"selftest: {len(checks) - len(bad)}/{len(checks)} ok")
    return 0 if not bad else 1


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("vol", nargs="?")
    ap.add_argument("tree", nargs="?")
    ap.add_argument("--threshold", type=int, default=0)
    ap.add_argument("--sph-obj", help="mesh given to the toolkit (restores its centring)")
    ap.add_argument("--open", action="store_true", help="open balls |q - c| < r")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--selftest", action="store_true")
    a = ap.parse_args()
    if a.selftest:
        return selftest()
    if not a.vol or not a.tree:
        ap.error("VOL and TREE are required")
    if a.tree.endswith(".sph") and not a.sph_obj:
        print("warning: .sph without --sph-obj: centres are taken as written", file=sys.stderr)
    obj = load_object(a.vol, a.threshold)
    stats = tree_stats(obj, load_tree(a.tree, a.sph_obj), a.open)
    if a.json:
        print(json.dumps(stats, indent=1))
    else:
        print(f"object voxels: {int(obj.sum())}")
        print("| level | spheres | excess % | excess points | missed voxels |")
        print("| ---: | ---: | ---: | ---: | ---: |")
        for s in stats:
            print(
                f"| {s['level']} | {s['spheres']} | {s['excess_pct']:.2f} | "
                f"{s['excess_points']} | {s['missed_voxels']} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
