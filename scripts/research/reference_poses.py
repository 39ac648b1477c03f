#!/usr/bin/env python3
"""Give a workspace the reference poses of an imported LLFF scene, to tell pose error from the renderer's.

  python3 scripts/research/reference_poses.py WORKSPACE LLFF_WORKSPACE NAMES

WORKSPACE is a `sparsenvs run` workspace (its scene/cameras.json is rewritten: work on a copy).
LLFF_WORKSPACE is the reference scene imported with `sparsenvs import-llff`; NAMES lists, one per
line, the photo file name behind each of its images in order (fern's `raw_names.txt`: line i is
`image<i>.png`). Every view of WORKSPACE takes the pose and focal of its reference image. The
renderer depends on the scene only up to a similarity, so the views' near / far bounds are kept
and multiplied by the ratio of the two sets of camera centres' spreads. Then `sparsenvs render
--workspace WORKSPACE` and `sparsenvs eval --workspace WORKSPACE` score the same photos with the
reference poses. Python's standard library only (no numpy on the project's machines).
"""
import json
import math
import os
import sys


def spread(centres):
    mean = [sum(c[i] for c in centres) / len(centres) for i in range(3)]
    return math.sqrt(sum((c[i] - mean[i]) ** 2 for c in centres for i in range(3)) / len(centres))


def main(workspace, reference, names_file):
    path = os.path.join(workspace, "scene", "cameras.json")
    scene = json.load(open(path))
    imported = {v["name"]: v for v in json.load(open(os.path.join(reference, "scene", "cameras.json")))["views"]}
    photo_names = [line.strip() for line in open(names_file) if line.strip()]
    by_photo = {}
    for index, photo in enumerate(photo_names):
        name = "image%03d.png" % index
        if name not in imported:
            sys.exit("%s: names %s for image %d, which %s does not hold" % (names_file, photo, index, reference))
        by_photo[photo] = imported[name]
    missing = [v["name"] for v in scene["views"] if v["name"] not in by_photo]
    if missing:
        sys.exit("%s: no reference pose for %s" % (names_file, ", ".join(missing)))
    references = [by_photo[v["name"]] for v in scene["views"]]
    scale = spread([r["cam_from_world"]["centre"] for r in references]) / spread(
        [v["cam_from_world"]["centre"] for v in scene["views"]])
    for view, ref in zip(scene["views"], references):
        view["cam_from_world"] = ref["cam_from_world"]
        view["near"] *= scale
        view["far"] *= scale
        # The reference focal at this workspace's image width (the principal point stays centred).
        for key in ("camera", "source_camera"):
            focal = ref["source_camera"]["fx"] * view[key]["width"] / ref["source_camera"]["width"]
            view[key]["fx"] = view[key]["fy"] = focal
    temporary = path + ".tmp"
    with open(temporary, "w") as out:
        json.dump(scene, out, indent=1)
        out.write("\n")
    os.replace(temporary, path)
    print("%s: %d views take the reference poses; bounds scaled by %.4f" % (path, len(references), scale))


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__.strip().splitlines()[2].strip())
    main(*sys.argv[1:])
