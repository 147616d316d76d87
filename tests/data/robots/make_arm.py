"""Writes the small test arm's meshes (run from this folder; numpy only)."""
import struct

import numpy as np


def tube(r_out, r_in, h, n):
    """A thick-walled tube along z (closed, outward), as (vertices, triangles)."""
    v, t = [], []
    for k in range(n):
        a = 2 * np.pi * k / n
        for r in (r_out, r_in):
            for z in (0.0, h):
                v.append((r * np.cos(a), r * np.sin(a), z))
    idx = lambda k, ring, top: 4 * (k % n) + 2 * ring + top
    for k in range(n):
        o0, o1 = idx(k, 0, 0), idx(k + 1, 0, 0)
        O0, O1 = idx(k, 0, 1), idx(k + 1, 0, 1)
        i0, i1 = idx(k, 1, 0), idx(k + 1, 1, 0)
        I0, I1 = idx(k, 1, 1), idx(k + 1, 1, 1)
        t += [(o0, o1, O1), (o0, O1, O0)]  # outer wall
        t += [(i0, I1, i1), (i0, I0, I1)]  # inner wall (facing the axis)
        t += [(O0, O1, I1), (O0, I1, I0)]  # top ring
        t += [(o0, i1, o1), (o0, i0, i1)]  # bottom ring
    return np.array(v), t


def write_stl(path, v, t):
    with open(path, "wb") as f:
        f.write(b"hdma test arm link1".ljust(80, b" "))
        f.write(struct.pack("<I", len(t)))
        for a, b, c in t:
            p, q, r = v[a], v[b], v[c]
            nrm = np.cross(q - p, r - p)
            nrm = nrm / (np.linalg.norm(nrm) or 1)
            f.write(struct.pack("<12fH", *nrm, *p, *q, *r, 0))


def write_obj(path, v, t):
    with open(path, "w") as f:
        f.write("# hdma test arm\n")
        for p in v:
            f.write("v %.6g %.6g %.6g\n" % tuple(p))
        for a, b, c in t:
            f.write("f %d %d %d\n" % (a + 1, b + 1, c + 1))


# link1: a tube in millimetres (the URDF scales it by 0.001), 40 mm wide, 120 mm long.
v, t = tube(20.0, 16.0, 120.0, 40)
write_stl("arm_description/meshes/link1.stl", v, t)
# link2: an open, thin L-shaped bracket (two plates, not watertight), in metres.
v = np.array([
    (0, -0.02, 0), (0.1, -0.02, 0), (0.1, 0.02, 0), (0, 0.02, 0),
    (0, -0.02, 0), (0, 0.02, 0), (0, 0.02, 0.06), (0, -0.02, 0.06),
])
t = [(0, 1, 2), (0, 2, 3), (4, 5, 6), (4, 6, 7)]
write_obj("arm_description/meshes/link2.obj", v, t)
# A visual mesh (never spherized).
write_obj("arm_description/meshes/link2_visual.obj", v, t)
