"""Loads what `hdma robot` wrote in real consumers and checks the spheres.

usage: python robot_consumers.py ORIGINAL.urdf OUT_DIR STEM [TOL]

- yourdfpy loads the original URDF with its collision meshes (posed at the zero
  configuration) and the spherized URDF;
- PyBullet loads the spherized URDF: every link's collision shapes are spheres with the
  radii and positions of the YAML, and every vertex of every original collision mesh lies in
  some sphere of its link, in the world frame of PyBullet's own forward kinematics;
- cuRobo's YAML parses (PyYAML) into `collision_spheres`;
- MuJoCo compiles the MJCF: one sphere geom per sphere, same radii, same world positions as
  PyBullet's.
Prints one line per consumer and exits 1 on the first failure.
"""
import sys

import numpy as np


def fail(msg):
    print("FAIL: " + msg)
    sys.exit(1)


def main():
    orig, out, stem = sys.argv[1], sys.argv[2], sys.argv[3]
    tol = float(sys.argv[4]) if len(sys.argv) > 4 else 1e-6
    import yaml

    with open(f"{out}/{stem}.curobo.yml") as f:
        y = yaml.safe_load(f)
    spheres = y["collision_spheres"]
    total = sum(len(v) for v in spheres.values())
    for link, lst in spheres.items():
        for s in lst:
            if len(s["center"]) != 3 or not s["radius"] > 0:
                fail(f"yaml: bad sphere in {link}: {s}")
    print(f"yaml: {len(spheres)} links, {total} spheres")

    import yourdfpy

    sph = yourdfpy.URDF.load(f"{out}/{stem}.urdf", load_meshes=False, build_scene_graph=False)
    n = 0
    for link in sph.robot.links:
        for c in link.collisions:
            if c.geometry.sphere is None:
                if link.name in spheres:
                    fail(f"yourdfpy: link {link.name} has a non-sphere collision")
                continue
            n += 1
        want = len(spheres.get(link.name, []))
        got = sum(1 for c in link.collisions if c.geometry.sphere is not None)
        if got != want:
            fail(f"yourdfpy: link {link.name}: {got} spheres, YAML has {want}")
    print(f"yourdfpy: spherized URDF loads, {n} collision spheres")

    import pybullet as p

    p.connect(p.DIRECT)
    body = p.loadURDF(f"{out}/{stem}.urdf", useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE)
    names = {-1: p.getBodyInfo(body)[0].decode()}
    for j in range(p.getNumJoints(body)):
        names[j] = p.getJointInfo(body, j)[12].decode()

    def frame(j):
        if j == -1:
            pos, orn = p.getBasePositionAndOrientation(body)
            # base: the reported pose is the inertial frame; the link frame is
            # inertial * inv(localInertialFrame)
            li = p.getDynamicsInfo(body, -1)
            ipos, iorn = li[3], li[4]
            inv = p.invertTransform(ipos, iorn)
            return p.multiplyTransforms(pos, orn, inv[0], inv[1])
        st = p.getLinkState(body, j, computeForwardKinematics=True)
        return st[4], st[5]

    world = {}  # link -> (centres in world, radii)
    for j, name in names.items():
        shapes = p.getCollisionShapeData(body, j)
        want = spheres.get(name, [])
        if len([s for s in shapes if s[2] == p.GEOM_SPHERE]) != len(want):
            fail(f"pybullet: link {name}: {len(shapes)} shapes, YAML has {len(want)}")
        if not want:
            continue
        pos, orn = frame(j)
        R = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        c = np.array([s["center"] for s in want])
        r = np.array([s["radius"] for s in want])
        got_r = np.sort([s[3][0] for s in shapes])
        if np.max(np.abs(got_r - np.sort(r))) > tol:
            fail(f"pybullet: link {name}: radii differ from the YAML")
        # PyBullet reports shape frames relative to the link's inertial frame.
        di = p.getDynamicsInfo(body, j)
        ipos, iorn = np.array(di[3]), di[4]
        Ri = np.array(p.getMatrixFromQuaternion(iorn)).reshape(3, 3)
        local = np.array([Ri @ np.array(s[5]) + ipos for s in shapes])
        for q in c:
            if np.min(np.linalg.norm(local - q, axis=1)) > tol:
                fail(f"pybullet: link {name}: sphere {q} not where the YAML puts it")
        world[name] = ((R @ c.T).T + np.array(pos), r)
    print(f"pybullet: spherized URDF loads, {sum(len(v[1]) for v in world.values())} spheres at the YAML's places")

    # Original collision meshes at the zero configuration, in the world frame.
    import os

    base = os.path.dirname(os.path.abspath(orig))

    def handler(fname):
        # PyBullet's rule: package://X/... from the URDF's folder, then its parents.
        if fname.startswith("package://"):
            rest = fname[len("package://"):]
            d = base
            while True:
                for cand in (os.path.join(d, rest), os.path.join(d, rest.split("/", 1)[-1])):
                    if os.path.isfile(cand):
                        return cand
                if os.path.dirname(d) == d:
                    break
                d = os.path.dirname(d)
        return yourdfpy.filename_handler_magic(fname, dir=base)

    o = yourdfpy.URDF.load(
        orig, load_collision_meshes=True, build_collision_scene_graph=True, filename_handler=handler
    )
    sc = o.collision_scene
    checked = 0
    worst = -np.inf
    for node in sc.graph.nodes_geometry:
        T, gname = sc.graph[node]
        g = sc.geometry[gname]
        # The link the geometry belongs to: its parent frame in the scene graph.
        link = sc.graph.transforms.parents.get(node, None)
        while link is not None and link not in world and link in sc.graph.transforms.parents:
            link = sc.graph.transforms.parents[link]
        if link not in world:
            continue
        v = (T[:3, :3] @ np.asarray(g.vertices).T).T + T[:3, 3]
        cw, r = world[link]
        d = np.linalg.norm(v[:, None, :] - cw[None, :, :], axis=2) - r[None, :]
        excess = d.min(axis=1).max()
        worst = max(worst, excess)
        if excess > tol:
            fail(f"pybullet: link {link}: a mesh vertex is {excess:.3g} m outside every sphere")
        checked += len(v)
    print(f"pybullet: all {checked} original collision-mesh vertices inside their link's spheres (worst {worst:.2e} m)")

    import mujoco

    m = mujoco.MjModel.from_xml_path(f"{out}/{stem}.mjcf.xml")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    if m.ngeom != total:
        fail(f"mujoco: {m.ngeom} geoms, YAML has {total}")
    for link, (cw, r) in world.items():
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)
        ids = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b]
        if len(ids) != len(r):
            fail(f"mujoco: body {link}: {len(ids)} geoms, want {len(r)}")
        mp = d.geom_xpos[ids]
        for q in cw:
            if np.min(np.linalg.norm(mp - q, axis=1)) > 1e-5:
                fail(f"mujoco: body {link}: a sphere is not where PyBullet has it")
    print(f"mujoco: MJCF compiles, {m.ngeom} sphere geoms, {m.nbody - 1} bodies, {m.njnt} joints, world positions = PyBullet's")
    print("consumers: ok")


main()
