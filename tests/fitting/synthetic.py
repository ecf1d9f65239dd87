"""Test data: depth images of the posed model by exact ray casting of its primitives.

A pinhole camera at the world origin looking along -z (camera = (x, -y, -z) of the world), the
same "projected-point" camera the fitting assumes; pixel centres are integers. Each pixel's
ray is intersected with every posed box and capped cylinder in their local frames.
"""

from __future__ import annotations

import numpy as np

from handviz.fitting.kinematics import ModelData, PoseBatch

KINECT = (588.0, 587.1, 320.0, 240.0)
SHAPE = (480, 640)


def _hit_box(o, d, ext):
    inv = 1.0 / np.where(np.abs(d) < 1e-12, 1e-12, d)
    t1, t2 = (-ext / 2 - o) * inv, (ext / 2 - o) * inv
    near = np.minimum(t1, t2).max(-1)
    far = np.maximum(t1, t2).min(-1)
    return np.where((far >= near) & (far > 0), np.maximum(near, 0), np.inf)


def _hit_cylinder(o, d, radius, height):
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1])
    c = o[:, 0] ** 2 + o[:, 1] ** 2 - radius**2
    disc = b * b - 4 * a * c
    root = np.sqrt(np.maximum(disc, 0))
    t_side = (-b - root) / (2 * np.maximum(a, 1e-12))
    z = o[:, 2] + t_side * d[:, 2]
    ok = (disc >= 0) & (a > 1e-12) & (np.abs(z) <= height / 2) & (t_side > 0)
    t_side = np.where(ok, t_side, np.inf)
    best = t_side
    for cap in (-height / 2, height / 2):
        dz = np.where(np.abs(d[:, 2]) < 1e-12, 1e-12, d[:, 2])
        t = (cap - o[:, 2]) / dz
        p = o + t[:, None] * d
        ok = (t > 0) & (p[:, 0] ** 2 + p[:, 1] ** 2 <= radius**2)
        best = np.minimum(best, np.where(ok, t, np.inf))
    return best


def render_depth(model, theta, intrinsics=KINECT, shape=SHAPE):
    """(depth image in mm of camera Z with 0 = no hit, hand mask) of one pose."""
    data = ModelData(model)
    batch = PoseBatch.compute(data, np.asarray(theta, float)[None])
    fx, fy, cx, cy = intrinsics
    joints = batch.joints()[0]
    zc = -joints[:, 2]
    u = fx * joints[:, 0] / zc + cx
    v = fy * -joints[:, 1] / zc + cy
    pad = 40 * fx / zc.min()
    u0, u1 = int(max(u.min() - pad, 0)), int(min(u.max() + pad, shape[1]))
    v0, v1 = int(max(v.min() - pad, 0)), int(min(v.max() + pad, shape[0]))
    vv, uu = np.mgrid[v0:v1, u0:u1]
    rays = np.stack([(uu - cx) / fx, -(vv - cy) / fy, -np.ones(uu.shape)], -1)
    rays = rays.reshape(-1, 3)
    prims = data.primitives
    t_best = np.full(len(rays), np.inf)
    for k in range(len(prims.names)):
        tf = batch.transforms[0, k]
        rot, trans = tf[:3, :3], tf[:3, 3]
        o = np.broadcast_to(-trans @ rot, rays.shape)
        d = rays @ rot
        if prims.box[k]:
            t = _hit_box(o, d, prims.dims[k])
        else:
            t = _hit_cylinder(o, d, prims.dims[k, 0], prims.dims[k, 1])
        t_best = np.minimum(t_best, t)
    depth = np.zeros(shape)
    # rays have camera-Z component 1, so t is the depth
    depth[v0:v1, u0:u1] = np.where(np.isfinite(t_best), t_best, 0.0).reshape(uu.shape)
    return depth, depth > 0


def backproject(depth, intrinsics=KINECT):
    """World points (P, 3) of the nonzero pixels."""
    fx, fy, cx, cy = intrinsics
    v, u = np.nonzero(depth)
    z = depth[v, u]
    x = (u - cx) * z / fx
    y = (v - cy) * z / fy
    return np.stack([x, -y, -z], axis=-1)


def frame(model, theta, noise_mm=0.0, seed=0, intrinsics=KINECT):
    """(points, depth, mask) of one pose; ``noise_mm`` Gaussian axial noise on the depth."""
    depth, mask = render_depth(model, theta, intrinsics)
    if noise_mm:
        rng = np.random.default_rng(seed)
        depth = np.where(mask, depth + rng.normal(scale=noise_mm, size=depth.shape), 0.0)
    return backproject(depth, intrinsics), depth, mask
