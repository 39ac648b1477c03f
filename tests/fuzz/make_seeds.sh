#!/usr/bin/env bash
# Writes the fuzzers' seed corpora into tests/fuzz/corpus/<harness>/seed_*: files that the project
# and the tools it reads from write (a workspace made by `sparsenvs run` on examples/fern3, its
# exports, COLMAP's model), and small valid files of each format written here. The minimised
# inputs of the findings (finding_*) are kept beside them by hand.
#   bash tests/fuzz/make_seeds.sh SPARSENVS_BINARY WORKSPACE
# WORKSPACE: a workspace after `run` on examples/fern3 (sfm, infer, render).
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=$1 ws=$2
out=tests/fuzz/corpus
mkdir -p "$out"/{exif,image_header,npy,colmap_model,cameras_json,camera_file,manifest,depth,ply,splat_ply,properties,furniture_archive,checkpoint}
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT

# Photos with their EXIF, made small (downscale keeps the EXIF block).
"$bin" downscale --images examples/fern3/images --out "$tmp/small" --max-size 48 >/dev/null
i=0; for f in "$tmp"/small/*; do cp "$f" "$out/exif/seed_photo_$i.jpg"; i=$((i + 1)); done
cp "$out/exif/seed_photo_0.jpg" "$out/image_header/seed_photo.jpg"

# The workspace's own files. Absolute paths in the manifest are made relative first.
cp "$ws/scene/cameras.json" "$out/cameras_json/seed_cameras.json"
cp "$ws/scene/cameras.json" "$out/camera_file/seed_cameras.json"
cp "$ws/renders/path.json" "$out/camera_file/seed_camera_path.json"
cp "$ws/scene/poses_bounds.npy" "$out/npy/seed_poses_bounds.npy"
"$bin" export --workspace "$ws" --format transforms --out "$tmp/transforms" >/dev/null
python3 - "$tmp/transforms/transforms.json" "$out/camera_file/seed_transforms.json" <<'PY'
import json, os, sys
t = json.load(open(sys.argv[1]))
for frame in t.get("frames", []): frame["file_path"] = "images/" + os.path.basename(frame["file_path"])
json.dump(t, open(sys.argv[2], "w"), indent=2)
PY
python3 - "$ws/manifest.json" "$out/manifest/seed_manifest.json" <<'PY'
import json, os, sys
m = json.load(open(sys.argv[1]))
def scrub(x):
    if isinstance(x, dict): return {scrub(k): scrub(v) for k, v in x.items()}
    if isinstance(x, list): return [scrub(v) for v in x]
    if isinstance(x, str) and os.path.isabs(x): return os.path.basename(x)
    return x
json.dump(scrub(m), open(sys.argv[2], "w"), indent=2)
PY
# COLMAP's model of the three photos: the harness's first byte says which file follows (0-2 binary
# cameras / images / points3D; 4-6 the same as text). The images file keeps its first image only.
"$bin" export --workspace "$ws" --format colmap-txt --out "$tmp/txt" >/dev/null
sparse="$ws/colmap/sparse/0"
python3 - "$sparse" "$tmp/txt" "$out/colmap_model" <<'PY'
import struct, sys, os
sparse, txt, out = sys.argv[1:]
def w(name, selector, data):
    open(os.path.join(out, name), "wb").write(bytes([selector]) + data)
w("seed_cameras_bin", 0, open(os.path.join(sparse, "cameras.bin"), "rb").read())
b = open(os.path.join(sparse, "images.bin"), "rb").read()
# One image: id, qvec, tvec, camera id, name, its 2-D points (truncated to 16).
p = 8
image_id, = struct.unpack_from("<I", b, p); p2 = p + 4 + 7 * 8 + 4
name_end = b.index(b"\0", p2)
n, = struct.unpack_from("<Q", b, name_end + 1)
k = min(n, 16)
head = b[p:name_end + 1] + struct.pack("<Q", k) + b[name_end + 9:name_end + 9 + 24 * k]
w("seed_images_bin", 1, struct.pack("<Q", 1) + head)
pts = open(os.path.join(sparse, "points3D.bin"), "rb").read()
w("seed_points3D_bin", 2, pts[:4096] if len(pts) > 4096 else pts)
for sel, name in ((4, "cameras.txt"), (5, "images.txt"), (6, "points3D.txt")):
    lines = open(os.path.join(txt, "sparse", "0", name), "rb").read().split(b"\n")
    # Long lines (an image's thousands of 2-D points, a point's track) kept to their first 48 values.
    w("seed_" + name.replace(".", "_"), sel, b"\n".join(b" ".join(l.split(b" ")[:48]) for l in lines[:24]) + b"\n")
PY

# Checkpoints: the default weights' header (its config, meta and tensor names) with only its small
# tensors kept, and variants whose meta records a lineage ("legs"), an average and a grown copy.
python3 - examples/weights/default/*.ckpt "$out/checkpoint" <<'PY'
import json, struct, sys
blob = open(sys.argv[1], "rb").read()
header = json.loads(blob[16:16 + struct.unpack("<Q", blob[8:16])[0]])
start = (16 + struct.unpack("<Q", blob[8:16])[0] + 63) // 64 * 64
def write(name, meta, tensors):
    table, data = [], b""
    for t in tensors:
        data += b"\0" * (-len(data) % 64)
        table.append(dict(t, offset=len(data)))
        data += blob[start + t["offset"]:start + t["offset"] + t["nbytes"]]
    text = json.dumps({"format": "sparsenvs-checkpoint", "version": 1, "config": header["config"], "tensors": table, "meta": meta}).encode()
    pre = b"SNVCKPT1" + struct.pack("<Q", len(text)) + text
    open(f"{sys.argv[2]}/{name}", "wb").write(pre + b" " * (-len(pre) % 64) + data)
small = [t for t in header["tensors"] if t["nbytes"] <= 128][:12]
meta = {k: v for k, v in header["meta"].items() if k != "options"}
meta["options"] = {k: v for k, v in header["meta"].get("options", {}).items() if not isinstance(v, list)}
write("seed_default_small.ckpt", meta, small)
write("seed_legs.ckpt", {"step": 200, "legs": [{"weights": "a.ckpt", "steps": 6000}, {"weights": "m.ckpt", "averaged_from": 3}]}, small[:3])
write("seed_average.ckpt", {"averaged_from": ["a.ckpt", "b.ckpt"]}, small[:2])
write("seed_grown.ckpt", {"step": 0, "grown_from": "g.ckpt", "grown_from_step": 900}, small[:1])
PY

# Small files of each format, written from their definitions.
python3 - "$out" <<'PY'
import struct, sys, zlib, zipfile, io, os
out = sys.argv[1]
def png(w, h, bit_depth, colour_type, rows):
    def chunk(t, d): return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xffffffff)
    raw = b"".join(b"\0" + r for r in rows)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bit_depth, colour_type, 0, 0, 0)) + \
        chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
open(f"{out}/image_header/seed_rgb.png", "wb").write(png(4, 3, 8, 2, [bytes(range(12))] * 3))
depth16 = png(4, 3, 16, 0, [struct.pack(">4H", 1000, 2000, 3000, 0)] * 3)
open(f"{out}/image_header/seed_gray16.png", "wb").write(depth16)
def npy(descr, shape, payload):
    header = "{'descr': '%s', 'fortran_order': False, 'shape': (%s), }" % (descr, "".join(f"{s}, " for s in shape))
    header += " " * ((64 - (10 + len(header) + 1) % 64) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + payload
depth = struct.pack("<12f", *[1.0 + 0.25 * i for i in range(12)])
open(f"{out}/npy/seed_float32.npy", "wb").write(npy("<f4", (3, 4), depth))
open(f"{out}/npy/seed_poses_bounds_f8.npy", "wb").write(npy("<f8", (1, 17), struct.pack("<17d", *([1, 0, 0, 0, 48, 0, 1, 0, 0, 36, 0, 0, 1, 4, 40, 1.5, 9]))))
open(f"{out}/depth/seed_npy", "wb").write(b"\0" + npy("<f4", (3, 4), depth))
open(f"{out}/depth/seed_pfm", "wb").write(b"\1" + b"Pf\n4 3\n-1.0\n" + depth)
open(f"{out}/depth/seed_png16", "wb").write(b"\2" + depth16)
verts = [(0.0, 0.0, 1.0, 255, 0, 0), (1.0, 0.5, 2.0, 0, 255, 0), (-1.0, 2.0, 3.5, 0, 0, 255)]
head = "ply\nformat %s 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n" \
       "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
open(f"{out}/ply/seed_binary.ply", "wb").write((head % "binary_little_endian").encode() + b"".join(struct.pack("<3f3B", *v) for v in verts))
open(f"{out}/ply/seed_ascii.ply", "wb").write(((head % "ascii") + "".join("%g %g %g %d %d %d\n" % v for v in verts)).encode())
# 3D Gaussian splatting PLYs: degree 1 as export writes it, and degree 3 as the reference trainer does.
def splat_ply(rest, rows):
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"] + ["f_rest_%d" % i for i in range(rest)] + \
            ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    head = "ply\nformat binary_little_endian 1.0\nelement vertex %d\n" % len(rows) + "".join("property float %s\n" % n for n in names) + "end_header\n"
    return head.encode() + b"".join(struct.pack("<%df" % len(names), *(r + [0.0] * (len(names) - len(r)))) for r in rows)
splats = [[0.0, 0.0, 1.0, 0, 0, 0, 0.5, -0.2, 0.1], [1.0, -0.5, 2.0, 0, 0, 0, -0.3, 0.4, 0.9]]
def with_tail(row, rest):
    return row + [0.01 * i for i in range(rest)] + [0.3, -4.0, -4.5, -5.0, 1.0, 0.0, 0.1, 0.0]
open(f"{out}/splat_ply/seed_degree1.ply", "wb").write(splat_ply(9, [with_tail(r, 9) for r in splats]))
open(f"{out}/splat_ply/seed_degree3.ply", "wb").write(splat_ply(45, [with_tail(r, 45) for r in splats]))
props = ("# a catalogue\nname=Seed catalogue\nlicense=CC-BY seed \xa9 someone\n"
         "id#1=Seed#box\nname#1=Caf\\u00e9 box\ncreator#1=Ann\nmodel#1=/seed/box/box.obj\n"
         "id#2=Seed#tri\nname#2 = Tri\\\n    angle\ncreator#2:Cy\nmodel#2=/seed/tri/tri.obj\nmodelRotation#2=0 0 1 -1 0 0 0 -1 0\n").encode("latin-1")
open(f"{out}/properties/seed_catalogue.properties", "wb").write(props)
box = ("mtllib box.mtl\n" + "".join(f"v {x} {y} {z}\n" for x in (0, 1) for y in (0, 1) for z in (0, 1)) +
       "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nusemtl painted\nf 1/1 2/2 4/3 3/4\nf 5/1 6/2 8/3 7/4\nf 1/1 5/2 7/3 3/4\n")
buffer = io.BytesIO()
with zipfile.ZipFile(buffer, "w") as z:
    z.writestr("PluginFurnitureCatalog.properties", props)
    z.writestr("seed/box/box.obj", box)
    z.writestr("seed/box/box.mtl", "newmtl painted\nKd 0.5 0.5 0.5\nmap_Kd tex.png\n")
    z.writestr("seed/box/tex.png", png(2, 2, 8, 2, [bytes([255, 0, 0, 0, 0, 255])] * 2))
    z.writestr("seed/tri/tri.obj", "mtllib tri.mtl\nv 0 0 0\nv 2 0 0\nv 0 1 0\nusemtl red\nf 1 2 3\n")
    z.writestr("seed/tri/tri.mtl", "newmtl red\nKd 1 0 0\n")
open(f"{out}/furniture_archive/seed_catalogue.sh3f", "wb").write(buffer.getvalue())
PY
du -sh "$out"
