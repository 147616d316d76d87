"""Draws docs/panda-spheres.png: PyBullet's Panda (its collision meshes) beside the spheres
`hdma robot` wrote for it, posed by PyBullet from the spherized URDF (TinyRenderer, no GPU).

usage: python docs/robot_picture.py ORIGINAL.urdf OUT_DIR STEM docs/panda-spheres.png
"""
import sys

import numpy as np
import pybullet as p
from PIL import Image

orig, out, stem, png = sys.argv[1:5]
p.connect(p.DIRECT)
pose = {1: -0.6, 3: -2.2, 5: 1.8}


def posed(path):
    b = p.loadURDF(path, useFixedBase=True)
    for j, q in pose.items():
        p.resetJointState(b, j, q)
    return b


def shot(bodies_to_show):
    view = p.computeViewMatrix([1.3, -1.1, 0.9], [0.0, 0.0, 0.45], [0, 0, 1])
    proj = p.computeProjectionMatrixFOV(40, 1.0, 0.1, 10)
    w = h = 480
    img = p.getCameraImage(w, h, view, proj, renderer=p.ER_TINY_RENDERER,
                           lightDirection=[1, -1, 2], shadow=0)[2]
    return np.reshape(np.array(img, dtype=np.uint8), (h, w, 4))[:, :, :3]


robot = posed(orig)
left = shot([robot])
# The spheres: one visual sphere body per sphere at PyBullet's world pose of the spherized URDF.
sph = posed(f"{out}/{stem}.urdf")
p.resetBasePositionAndOrientation(robot, [0, 0, -50], [0, 0, 0, 1])
colors = [[0.85, 0.35, 0.25, 1], [0.25, 0.55, 0.85, 1], [0.35, 0.7, 0.35, 1], [0.9, 0.7, 0.2, 1]]
names = {-1: p.getBodyInfo(sph)[0].decode()}
for j in range(p.getNumJoints(sph)):
    names[j] = p.getJointInfo(sph, j)[12].decode()
shown = []
for j, name in names.items():
    shapes = p.getCollisionShapeData(sph, j)
    if not shapes:
        continue
    if j == -1:
        lp, lo = p.getBasePositionAndOrientation(sph)
    else:
        st = p.getLinkState(sph, j, computeForwardKinematics=True)
        lp, lo = st[0], st[1]  # inertial frame: PyBullet's shape frames are relative to it
    for s in shapes:
        wp, _ = p.multiplyTransforms(lp, lo, s[5], s[6])
        vs = p.createVisualShape(p.GEOM_SPHERE, radius=s[3][0], rgbaColor=colors[j % 4])
        shown.append(p.createMultiBody(baseVisualShapeIndex=vs, basePosition=wp))
p.resetBasePositionAndOrientation(sph, [0, 0, -50], [0, 0, 0, 1])
right = shot(shown)
Image.fromarray(np.concatenate([left, right], axis=1)).save(png, optimize=True)
print(f"wrote {png}: {len(shown)} spheres")
