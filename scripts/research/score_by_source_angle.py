#!/usr/bin/env python3
"""How a Blender scene's per-view scores follow the angle between each target and its sources.

  python3 scripts/research/score_by_source_angle.py PER_VIEW_CSV [SCENE=../shared/data/blender/lego] [SPLIT_DEG=12]

PER_VIEW_CSV is what `sparsenvs eval-blender` writes (columns view, sources, psnr, ...). A view's
angle is the mean, over its sources, of the angle between the target's viewing direction and the
source's, from the scene's transforms_train.json / transforms_test.json (a Blender camera looks
along its -z axis). Prints each view, then the correlation of PSNR with that angle, the slope of
the least-squares line, and the mean PSNR of the views on either side of SPLIT_DEG.
Python's standard library only (no numpy on the project's machines).
"""
import csv
import json
import math
import os
import sys

from source_parallax import angle  # degrees between two vectors


def directions(scene, split):
    frames = json.load(open(os.path.join(scene, "transforms_%s.json" % split)))["frames"]
    out = {}
    for frame in frames:
        m = frame["transform_matrix"]
        out["%s_%s.png" % (split, os.path.basename(frame["file_path"]))] = [-m[0][2], -m[1][2], -m[2][2]]
    return out


def main(per_view, scene="../shared/data/blender/lego", split_deg="12"):
    split_deg = float(split_deg)
    train, test = directions(scene, "train"), directions(scene, "test")
    angles, scores = [], []
    for row in csv.DictReader(open(per_view)):
        if row["view"] not in test:
            sys.exit("%s: view %s is not a test view of %s" % (per_view, row["view"], scene))
        sources = row["sources"].split()
        unknown = [s for s in sources if s not in train]
        if unknown:
            sys.exit("%s: sources %s are not train views of %s" % (per_view, " ".join(unknown), scene))
        mean_angle = sum(angle(test[row["view"]], train[s]) for s in sources) / len(sources)
        angles.append(mean_angle)
        scores.append(float(row["psnr"]))
        print("%-16s %6.2f dB  sources %5.1f deg" % (row["view"], scores[-1], mean_angle))
    if len(scores) < 3:
        sys.exit("%s: fewer than 3 views" % per_view)
    ma, ms = sum(angles) / len(angles), sum(scores) / len(scores)
    sxy = sum((a - ma) * (s - ms) for a, s in zip(angles, scores))
    sxx, syy = sum((a - ma) ** 2 for a in angles), sum((s - ms) ** 2 for s in scores)
    print("views %d, mean %.2f dB; correlation %.2f, slope %.3f dB per degree" % (len(scores), ms, sxy / math.sqrt(sxx * syy), sxy / sxx))
    for name, keep in (("sources >= %g deg" % split_deg, lambda a: a >= split_deg), ("sources < %g deg" % split_deg, lambda a: a < split_deg)):
        part = [s for a, s in zip(angles, scores) if keep(a)]
        if part:
            print("%s: %d views, %.2f dB" % (name, len(part), sum(part) / len(part)))


if __name__ == "__main__":
    if not 2 <= len(sys.argv) <= 4:
        sys.exit(__doc__.strip().splitlines()[2].strip())
    main(*sys.argv[1:])
