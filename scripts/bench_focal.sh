#!/usr/bin/env bash
# The focal `sfm` finds for photos without an EXIF focal, against the focal of a many-photo
# reconstruction of the same capture. Each SCENE is an LLFF folder holding its photos in images/
# and their reconstruction in sparse/0, as `sparsenvs prepare` writes it from a photo collection
# (the validation collections of docs/training.md carry no EXIF focal). From photos k, k+2, k+4
# of images/ at k = 0, n/4, n/2, 3n/4 (OFFSETS="0 2" takes pairs), sfm runs on each set. Appends
# CSV rows (the header when the file is new):
#   scene,first,photos,status,focal_ratio,reference_ratio,error_percent,seconds
# (focal_ratio: the focal over the longer side; status failed where sfm placed fewer than all)
#   bash scripts/bench_focal.sh OUT.csv SCENE...
set -uo pipefail
cd "$(dirname "$0")/.."
(($# >= 2)) || { sed -n '2,10p' "$0" >&2; exit 2; }
out=$1; shift
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
offsets=(${OFFSETS:-0 2 4})
work=$(dirname "$out")/focal_sets
mkdir -p "$work"
[[ -s $out ]] || echo "scene,first,photos,status,focal_ratio,reference_ratio,error_percent,seconds" > "$out"
# The focal over the longer side of a COLMAP binary model's first camera.
focal_ratio() {
  python3 - "$1/cameras.bin" <<'PY'
import struct, sys
b = open(sys.argv[1], "rb").read()
_, model, width, height = struct.unpack("<iiQQ", b[8:32])
print(struct.unpack("<d", b[32:40])[0] / max(width, height))
PY
}
for scene in "$@"; do
  [[ -f $scene/sparse/0/cameras.bin && -d $scene/images ]] || { echo "bench_focal: $scene: no images/ and sparse/0 (run sparsenvs prepare)" >&2; exit 1; }
  name=$(basename "$scene")
  reference=$(focal_ratio "$scene/sparse/0")
  mapfile -t photos < <(ls "$scene/images" | sort)
  n=${#photos[@]}
  for first in 0 $((n / 4)) $((n / 2)) $((3 * n / 4)); do
    set_dir=$work/${name}_$first
    rm -rf "$set_dir" && mkdir -p "$set_dir/images"
    for k in "${offsets[@]}"; do cp "$scene/images/${photos[first + k]}" "$set_dir/images/"; done
    start=$(date +%s%N)
    if "$bin" sfm --images "$set_dir/images" --workspace "$set_dir/ws" > "$set_dir/sfm.log" 2>&1; then
      seconds=$(( ($(date +%s%N) - start) / 1000000 ))
      python3 -c "import sys; r, ref = float(sys.argv[1]), float(sys.argv[2]); print('%s,%s,%d,ok,%.4f,%.4f,%.1f,%.1f' % (sys.argv[3], sys.argv[4], len(sys.argv[5].split()), r, ref, 100 * (r / ref - 1), float(sys.argv[6]) / 1000))" \
        "$(focal_ratio "$set_dir/ws/colmap/sparse/0")" "$reference" "$name" "$first" "${offsets[*]}" "$seconds" >> "$out"
    else
      echo "$name,$first,${#offsets[@]},failed,,$reference,," >> "$out"
    fi
  done
done
