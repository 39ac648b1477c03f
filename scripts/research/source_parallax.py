#!/usr/bin/env python3
"""How far apart training sources sit, against fern's protocol and fern's raw photos.

The parallax of a source is the angle, at the target view's focus point, between the target's
camera centre and the source's. The focus point lies on the target's optical axis: for
forward-facing scenes at the depth LLFF's spiral focuses on, 1 / (0.25 / near + 0.75 / far) from
the view's bounds; for object scenes at the distance of the point nearest to every optical axis.
Training draws are simulated as `sparsenvs train` makes them (DrawSources in
pipeline/render/training_data.cc): a target, V = 2..4 sources drawn from its k·V nearest views
(camera-centre distance for forward-facing scenes, viewing-direction angle for object ones).

  python3 scripts/research/source_parallax.py [DATA=../shared/data]

Prints, per training scene and pool factor k = 2, 3, 4, the median and 90th percentile of the
mean parallax of a step's sources, then the same for fern's test views under the protocol
(3 nearest of the other views) and for the held-out raw photos of `sparsenvs run` with
IMG_4026 / 4030 / 4034 as sources (LLFF images 0, 4, 8; raw_names.txt maps the two).
Python's standard library only (no numpy on the project's machines).
"""
import json
import math
import os
import random
import statistics
import struct
import sys


def load_npy(path):
    data = open(path, "rb").read()
    if data[:6] != b"\x93NUMPY":
        sys.exit(f"{path}: not a .npy file")
    header_len = struct.unpack("<H", data[8:10])[0]
    header = eval(data[10:10 + header_len].decode())  # a Python dict literal, by the format's definition
    if header["descr"] != "<f8" or header["fortran_order"]:
        sys.exit(f"{path}: expected little-endian float64 in C order")
    rows, cols = header["shape"]
    values = struct.unpack(f"<{rows * cols}d", data[10 + header_len:10 + header_len + 8 * rows * cols])
    return [values[i * cols:(i + 1) * cols] for i in range(rows)]


def sub(a, b):
    return [x - y for x, y in zip(a, b)]


def dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def norm(a):
    return math.sqrt(dot(a, a))


def angle(a, b):
    return math.degrees(math.acos(max(-1.0, min(1.0, dot(a, b) / (norm(a) * norm(b))))))


def solve3(m, b):
    def det(x):
        return (x[0][0] * (x[1][1] * x[2][2] - x[1][2] * x[2][1]) - x[0][1] * (x[1][0] * x[2][2] - x[1][2] * x[2][0])
                + x[0][2] * (x[1][0] * x[2][1] - x[1][1] * x[2][0]))
    d = det(m)
    out = []
    for k in range(3):
        mk = [row[:] for row in m]
        for i in range(3):
            mk[i][k] = b[i]
        out.append(det(mk) / d)
    return out


def axes_centre(axes):
    """The point nearest (least squares) to every optical axis [(centre, unit direction)]."""
    a = [[0.0] * 3 for _ in range(3)]
    b = [0.0] * 3
    for c, d in axes:
        for i in range(3):
            for j in range(3):
                p = (1.0 if i == j else 0.0) - d[i] * d[j]
                a[i][j] += p
                b[i] += p * c[j]
    return solve3(a, b)


def read_views(folder):
    """[(centre, forward unit vector, focus depth)] per view, and whether the scene is forward-facing."""
    axes, depths = [], []
    if os.path.exists(os.path.join(folder, "poses_bounds.npy")):
        for r in load_npy(os.path.join(folder, "poses_bounds.npy")):
            m = [r[0:5], r[5:10], r[10:15]]  # 3x5: three axes, the centre, (H, W, focal); then near, far
            axes.append(([m[i][3] for i in range(3)], [-m[i][2] for i in range(3)]))  # column 2 points backwards
            depths.append(1.0 / (0.25 / r[15] + 0.75 / r[16]))
    else:
        for f in json.load(open(os.path.join(folder, "transforms.json")))["frames"]:
            t = f["transform_matrix"]
            d = [-t[i][2] for i in range(3)]  # OpenGL axes: the camera looks along -z
            axes.append(([t[i][3] for i in range(3)], [x / norm(d) for x in d]))
    # ClassifySceneKind (io/scene.cc): forward-facing when every view is within 50° of the mean direction.
    mean = [sum(d[i] for _, d in axes) for i in range(3)]
    forward = norm(mean) > 1e-9 and all(angle(d, mean) <= 50.0 for _, d in axes)
    if not forward or not depths:
        centre = axes_centre(axes)
        depths = [norm(sub(c, centre)) for c, _ in axes]
    return [(c, d, depth) for (c, d), depth in zip(axes, depths)], forward


def parallax(views, target, source):
    c, d, depth = views[target]
    focus = [c[i] + depth * d[i] for i in range(3)]
    return angle(sub(c, focus), sub(views[source][0], focus))


def nearest(views, forward, target, candidates, count):
    if forward:
        key = lambda s: norm(sub(views[s][0], views[target][0]))
    else:
        key = lambda s: angle(views[s][1], views[target][1])
    return sorted((s for s in candidates if s != target), key=key)[:count]


def mean_parallax(views, target, sources):
    return statistics.mean(parallax(views, target, s) for s in sources)


def main():
    data = sys.argv[1] if len(sys.argv) > 1 else "../shared/data"
    train = os.path.join(data, "train")
    rng = random.Random(0)
    print("scene,kind,views," + ",".join(f"k{k}_median,k{k}_p90" for k in (2, 3, 4)))
    for name in sorted(os.listdir(train)):
        views, forward = read_views(os.path.join(train, name))
        n = len(views)
        cells = []
        for k in (2, 3, 4):
            values = []
            for _ in range(400):
                target = rng.randrange(n)
                v = min(n - 1, rng.randint(2, 4))
                pool = nearest(views, forward, target, range(n), min(n - 1, k * v))
                values.append(mean_parallax(views, target, rng.sample(pool, v)))
            values.sort()
            cells += [f"{statistics.median(values):.1f}", f"{values[int(0.9 * len(values))]:.1f}"]
        print(f"{name},{'forward' if forward else 'object'},{n}," + ",".join(cells))
    fern, forward = read_views(os.path.join(data, "llff/fern"))
    others = [i for i in range(len(fern)) if i % 8]
    protocol = [mean_parallax(fern, t, nearest(fern, forward, t, others, 3)) for t in range(0, len(fern), 8)]
    raw = [mean_parallax(fern, t, (0, 4, 8)) for t in (2, 6, 10, 14, 17)]
    print("fern protocol (test views 0, 8, 16): " + " / ".join(f"{p:.1f}" for p in protocol))
    print("fern raw photos (IMG_4028 / 4032 / 4036 / 4040 / 4043 from 4026 / 4030 / 4034): " + " / ".join(f"{p:.1f}" for p in raw))


if __name__ == "__main__":
    main()
