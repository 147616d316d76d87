#!/usr/bin/env python3
"""The spheretree toolkit's makeTreeMedial (Bradshaw & O'Sullivan) on voxel objects: mesh, run,
time, and count the excess of every level with benches/sphere_excess.py. Run through
benches/toolkit.sh, which builds the toolkit and the virtualenv first.

    python benches/toolkit.py --bin PATH/makeTreeMedial --out-dir DIR [--commit SHA]
                              [--branch 8] [--depth 3] [--skip-run] VOL ...

Mesh (our choice, the toolkit needs a closed triangle mesh): the binary object `value > 0`,
padded by one background voxel on every side so that the surface closes, through
scikit-image's `measure.marching_cubes` (Lewiner) at iso-level 0.5; vertices mapped back to
voxel-index space (x, y, z), voxel (x, y, z) centred at (x, y, z) (the array is (Z, Y, X):
columns reversed, minus the padding), triangles wound counter-clockwise seen from outside
(positive signed volume); then every vertex coordinate is moved by a seeded uniform offset in
[-0.001, 0.001] voxel (--jitter; 0 disables): without it makeTreeMedial (HEAD of mlund/
spheretree) crashes with SIGSEGV in Voronoi3D::deletableSearch on marching-cubes meshes of
voxel objects (the exact half-integer, axis-aligned vertices give degenerate Voronoi input;
seen on synthetic_ball16_r7); written as DIR/NAME.obj with `f a//a b//b c//c` faces (the toolkit's
OBJ loader accepts only `a/b/c` or `a//c`) and per-vertex normals. The mesh is checked closed
and edge-manifold (every edge in exactly two triangles, once each way) before the run.

makeTreeMedial flags: the toolkit's README/EXAMPLES.txt line for makeTreeMedial ("use medial
algorithms without optimiser") with -depth 3 instead of its -depth 1:
  -branch 8 -depth 3 -testerLevels 2 -numCover 10000 -minCover 5 -initSpheres 1000
  -minSpheres 200 -erFact 2 -nopause -expand -merge
(no -verify: its checks are O(triangles^2), hours at these sizes; the edge checks here replace
its edge checks, and --check-intersections runs an exact self-intersection test; -verify's
float tri-tri test reports 50 "Bad Faces" on synthetic_ball16_r7's mesh where the exact test
finds none). makeTreeMedial builds depth + 1 levels (root, <= 8, <= 64, <= 512 spheres) and writes
DIR/NAME-medial.sph. Wall time is measured around the process (loading, sampling, Voronoi,
construction, its own evaluation and writing); user/sys time and peak RSS from wait4.

Evaluation (sphere_excess.py): levels 1..depth, closed spheres, lattice points of the whole
lattice; the toolkit's sphere centres are moved back by the mesh bounding-box centre (the
toolkit centres the mesh and does not undo it when saving).

Writes DIR/results.json and prints a Markdown table on stdout; progress on stderr.
"""

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import sphere_excess  # noqa: E402

FLAGS_TEMPLATE = [
    "-branch", "{branch}", "-depth", "{depth}", "-testerLevels", "2", "-numCover", "10000",
    "-minCover", "5", "-initSpheres", "1000", "-minSpheres", "200", "-erFact", "2",
    "-nopause", "-expand", "-merge",
]  # fmt: skip


def log(msg):
    print(f"toolkit: {msg}", file=sys.stderr, flush=True)


def make_mesh(obj, path, jitter=1e-3, check_intersections=False, write=True, seed=0):
    """Marching cubes of the padded binary object, written as OBJ in voxel-index (x, y, z),
    every vertex coordinate moved by a seeded uniform offset in [-jitter, jitter]."""
    import numpy as np
    from skimage import measure

    padded = np.pad(obj.astype(np.float32), 1, mode="constant", constant_values=0)
    verts, faces, normals, _ = measure.marching_cubes(padded, level=0.5)
    verts = verts[:, ::-1] - 1.0  # (z, y, x) of the padded array -> (x, y, z) of the input
    normals = normals[:, ::-1]
    faces = faces.astype(np.int64)
    # Orientation: positive signed volume = counter-clockwise seen from outside.
    v0, v1, v2 = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    vol6 = float(np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum())
    if vol6 < 0:
        faces = faces[:, ::-1].copy()
        vol6 = -vol6
    # Vertex normals pointing outwards (marching_cubes' gradient normals, reversed if needed).
    fn = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    acc = np.zeros_like(verts)
    for k in range(3):
        np.add.at(acc, faces[:, k], fn)
    if np.einsum("ij,ij->", acc, normals) < 0:
        normals = -normals
    inter = None
    if check_intersections:
        v2 = np.rint(verts * 2).astype(np.int64)
        assert np.abs(v2 - verts * 2).max() < 1e-6, "vertices not on half-integers"
        inter = self_intersections(v2, faces)
    if jitter > 0:
        verts = verts + np.random.default_rng(seed).uniform(-jitter, jitter, verts.shape)
    # Closed and edge-manifold: each directed edge once, and its reverse once.
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    n = len(verts)
    key = e[:, 0] * n + e[:, 1]
    rkey = e[:, 1] * n + e[:, 0]
    uniq, cnt = np.unique(key, return_counts=True)
    dup_directed = int((cnt > 1).sum())
    missing_reverse = int((~np.isin(rkey, uniq)).sum())
    degenerate = int((np.linalg.norm(fn, axis=1) == 0).sum())
    euler = n - len(uniq) // 2 + len(faces)  # V - E + F (E = directed edges / 2)
    with open(path if write else os.devnull, "w") as f:
        f.write("# marching cubes (skimage, level 0.5) of the 1-voxel-padded binary object,\n")
        f.write("# voxel-index coordinates x y z; written by hdma benches/toolkit.py\n")
        for (x, y, z), (a, b, c) in zip(verts, normals):
            f.write(f"v {x:.6f} {y:.6f} {z:.6f}\nvn {a:.6f} {b:.6f} {c:.6f}\n")
        for a, b, c in faces + 1:
            f.write(f"f {a}//{a} {b}//{b} {c}//{c}\n")
    return {
        "vertices": n,
        "triangles": int(len(faces)),
        "volume": vol6 / 6.0,
        "euler_characteristic": int(euler),
        "duplicate_directed_edges": dup_directed,
        "edges_without_reverse": missing_reverse,
        "degenerate_triangles": degenerate,
        "closed_manifold": dup_directed == 0 and missing_reverse == 0 and degenerate == 0,
        "jitter": jitter,
        "self_intersecting_pairs": inter,
    }


def self_intersections(verts2, faces, chunk=1 << 20):
    """Exact count of pairs of triangles that share no vertex and intersect or touch (closed
    triangles), by the separating-axis test in integer arithmetic. `verts2`: int64 vertex
    coordinates times 2 (marching cubes at level 0.5 on binary data puts every vertex on a
    half-integer), `faces`: (n, 3). Candidates: triangles of the same or a neighbouring
    marching-cubes cell (a triangle lies in the closed cell of its centroid's floor)."""
    import numpy as np

    tri = verts2[faces]  # (n, 3, 3)
    n = len(faces)
    cell = np.floor(tri.sum(1) / 6.0).astype(np.int64)  # centroid / 2, floored
    cell -= cell.min(0) - 1
    dims = cell.max(0) + 2
    key = (cell[:, 2] * dims[1] + cell[:, 1]) * dims[0] + cell[:, 0]
    order = np.argsort(key, kind="stable")
    skey = key[order]
    lo, hi = tri.min(1), tri.max(1)
    count = 0
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                nk = key + (dz * dims[1] + dy) * dims[0] + dx
                a = np.searchsorted(skey, nk, "left")
                b = np.searchsorted(skey, nk, "right")
                cnt = b - a
                ii = np.repeat(np.arange(n), cnt)
                start = np.repeat(a - np.cumsum(cnt) + cnt, cnt)
                jj = order[start + np.arange(len(ii))]
                keep = ii < jj
                ii, jj = ii[keep], jj[keep]
                keep = np.all((lo[jj] <= hi[ii]) & (hi[jj] >= lo[ii]), axis=1)
                ii, jj = ii[keep], jj[keep]
                fi, fj = faces[ii], faces[jj]
                share = (fi[:, :, None] == fj[:, None, :]).any((1, 2))
                ii, jj = ii[~share], jj[~share]
                for c0 in range(0, len(ii), chunk):
                    A, B = tri[ii[c0 : c0 + chunk]], tri[jj[c0 : c0 + chunk]]
                    eA, eB = np.roll(A, -1, 1) - A, np.roll(B, -1, 1) - B
                    nA, nB = np.cross(eA[:, 0], eA[:, 1]), np.cross(eB[:, 0], eB[:, 1])
                    axes = [nA, nB]
                    axes += [np.cross(eA[:, u], eB[:, w]) for u in range(3) for w in range(3)]
                    axes += [np.cross(nA, eA[:, u]) for u in range(3)]
                    axes += [np.cross(nB, eB[:, u]) for u in range(3)]
                    sep = np.zeros(len(A), dtype=bool)
                    for ax in axes:
                        pa = np.einsum("mkd,md->mk", A, ax)
                        pb = np.einsum("mkd,md->mk", B, ax)
                        sep |= (pa.max(1) < pb.min(1)) | (pb.max(1) < pa.min(1))
                    count += int((~sep).sum())
    return count


def run_toolkit(binary, obj_path, flags, log_path):
    cmd = [binary] + flags + [obj_path]
    log(" ".join(cmd))
    if shutil.which("stdbuf"):
        cmd = ["stdbuf", "-oL"] + cmd  # keep the log of a run that crashes
    with open(log_path, "w") as lf:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=lf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    return {
        "command": cmd,
        "rc": p.returncode,
        "wall_s": wall,
        "user_s": ru.ru_utime,
        "sys_s": ru.ru_stime,
        "max_rss_mib": ru.ru_maxrss / 1024.0,
    }


def toolkit_eval(sph_path):
    """The toolkit's own evaluation block appended to the .sph (text after the nodes)."""
    with open(sph_path) as f:
        lines = f.read().splitlines()
    lv, br = (int(v) for v in lines[0].split()[:2])
    nodes = sum(br**k for k in range(lv))
    return "\n".join(lines[1 + nodes :]).strip()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True, help="makeTreeMedial")
    ap.add_argument("--out-dir", required=True)
    ap.add_argument("--commit", default=None, help="toolkit commit, recorded in results.json")
    ap.add_argument("--branch", type=int, default=8)
    ap.add_argument("--depth", type=int, default=3)
    ap.add_argument("--threshold", type=int, default=0)
    ap.add_argument("--skip-run", action="store_true", help="evaluate existing .sph files")
    ap.add_argument("--jitter", type=float, default=1e-3, help="vertex jitter, voxels")
    ap.add_argument("--check-intersections", action="store_true",
                    help="exact self-intersection test of the (unjittered) mesh")  # fmt: skip
    ap.add_argument("--jobs", type=int, default=1, help="toolkit runs at a time (default 1)")
    ap.add_argument("vols", nargs="+")
    a = ap.parse_args()
    os.makedirs(a.out_dir, exist_ok=True)
    flags = [f.format(branch=a.branch, depth=a.depth) for f in FLAGS_TEMPLATE]
    res_path = os.path.join(a.out_dir, "results.json")
    old = {}
    if a.skip_run and os.path.exists(res_path):
        with open(res_path) as f:
            old = {o["name"]: o for o in json.load(f).get("objects", [])}
    objects = []
    prepared = []
    for vol in a.vols:  # 1. meshes (and, with --skip-run, the recorded runs)
        name = os.path.basename(vol)
        for suf in (".vol", ".longvol", ".pgm3d"):
            if name.endswith(suf):
                name = name[: -len(suf)]
        obj = sphere_excess.load_object(vol, a.threshold)
        n_obj = int(obj.sum())
        log(f"{name}: {obj.shape[::-1]} grid (x, y, z), {n_obj} object voxels")
        obj_path = os.path.join(a.out_dir, name + ".obj")
        sph_path = os.path.join(a.out_dir, name + "-medial.sph")
        run_path = os.path.join(a.out_dir, name + ".run.json")
        entry = {"name": name, "vol": os.path.abspath(vol), "dims_xyz": list(obj.shape[::-1]),
                 "object_voxels": n_obj}  # fmt: skip
        if a.skip_run:
            rec = old.get(name, {})
            if os.path.exists(run_path):
                with open(run_path) as f:
                    rec = json.load(f)
            entry["mesh"] = rec.get("mesh")
            entry["run"] = rec.get("run")
            if a.check_intersections:
                m = make_mesh(obj, obj_path, a.jitter, check_intersections=True, write=False)
                entry["mesh"] = {**(entry["mesh"] or m),
                                 "self_intersecting_pairs": m["self_intersecting_pairs"]}  # fmt: skip
                log(f"{name}: {m['self_intersecting_pairs']} self-intersecting triangle pairs")
        else:
            t0 = time.perf_counter()
            entry["mesh"] = make_mesh(obj, obj_path, a.jitter, check_intersections=a.check_intersections)
            entry["mesh"]["seconds"] = time.perf_counter() - t0
            log(f"{name}: mesh {entry['mesh']}")
            if not entry["mesh"]["closed_manifold"]:
                log(f"{name}: WARNING mesh is not a closed edge-manifold")
            if os.path.exists(sph_path):
                os.remove(sph_path)
        prepared.append((entry, obj, obj_path, sph_path, run_path))

    def one_run(item):  # 2. the toolkit, --jobs at a time
        entry, _, obj_path, _, run_path = item
        name = entry["name"]
        entry["run"] = run_toolkit(a.bin, obj_path, flags, os.path.join(a.out_dir, name + ".log"))
        entry["run"]["concurrent_jobs"] = min(a.jobs, len(prepared))
        with open(run_path, "w") as f:
            json.dump({"mesh": entry["mesh"], "run": entry["run"], "flags": flags,
                       "commit": a.commit}, f, indent=1)  # fmt: skip
        log(f"{name}: rc {entry['run']['rc']}, {entry['run']['wall_s']:.1f} s wall, "
            f"{entry['run']['user_s']:.1f} s user")  # fmt: skip

    if not a.skip_run:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as ex:
            list(ex.map(one_run, prepared))

    for entry, obj, obj_path, sph_path, _ in prepared:  # 3. evaluation
        name = entry["name"]
        if not os.path.exists(sph_path):
            log(f"{name}: no {sph_path}")
            entry["levels"] = None
            objects.append(entry)
            continue
        levels = sphere_excess.load_tree(sph_path, obj_path)
        entry["sph_centre_offset"] = sphere_excess.obj_bbox_centre(obj_path)
        t0 = time.perf_counter()
        entry["levels"] = sphere_excess.tree_stats(obj, levels)
        entry["eval_seconds"] = time.perf_counter() - t0
        entry["toolkit_own_eval"] = toolkit_eval(sph_path)
        for s in entry["levels"]:
            log(f"{name}: level {s['level']}: {s['spheres']} spheres, excess "
                f"{s['excess_pct']:.2f} %, missed {s['missed_voxels']}")  # fmt: skip
        objects.append(entry)
    out = {
        "tool": "spheretree toolkit makeTreeMedial (github.com/mlund/spheretree)",
        "commit": a.commit,
        "binary": os.path.abspath(a.bin),
        "flags": flags,
        "mesh_method": "skimage.measure.marching_cubes (lewiner), level 0.5, binary object padded "
        "by 1 background voxel, voxel-index (x, y, z) coordinates, outward CCW, vertices "
        "jittered uniformly in [-j, j] (seed 0; j in each mesh entry)",
        "excess_definition": "lattice points (whole lattice) in the union of a level's closed "
        "spheres that are not object voxels, percent of object voxels; missed = object voxels "
        "outside the union",
        "host": {"machine": platform.machine(), "cpus": os.cpu_count(),
                 "python": platform.python_version()},  # fmt: skip
        "objects": objects,
    }
    try:
        import numpy
        import skimage

        out["host"]["numpy"] = numpy.__version__
        out["host"]["skimage"] = skimage.__version__
    except ImportError:
        pass
    with open(res_path, "w") as f:
        json.dump(out, f, indent=1)
    log(f"wrote {res_path}")
    print(render(out))


def render(res):
    lines = [
        f"makeTreeMedial {res['commit'] or '?'}: `{' '.join(res['flags'])}`",
        "",
        "| object | level | spheres | excess % | missed voxels | toolkit wall / user CPU |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for o in res["objects"]:
        run = o.get("run") or {}
        t = "?"
        if run.get("wall_s") is not None:
            t = f"{run['wall_s']:.0f} s / {run['user_s']:.0f} s"
        if not o.get("levels"):
            why = f"rc {run.get('rc')}" if run else "not run"
            lines.append(f"| {o['name']} | – | – | – | – | {t} ({why}, no tree) |")
            continue
        for s in o["levels"]:
            miss = f"{s['missed_voxels']} ({s['missed_pct']:.2f} %)"
            lines.append(f"| {o['name']} | {s['level']} | {s['spheres']} | "
                         f"{s['excess_pct']:.1f} | {miss} | {t if s['level'] == 1 else ''} |")  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    main()
