#!/usr/bin/env bash
# Pose accuracy of `sfm` on fern's raw phone photos against the LLFF release's poses: every triple
# of consecutive photos and four disjoint pairs. Appends CSV rows (default bench/poses.csv; the
# header is written when the file is new):
#   set,photos,mapper,max_num_features,max_image_size,registered,max_rotation_deg,max_centre_percent,
#   focal_percent,seconds,max_relative_rotation_deg
# (rotation after the Umeyama alignment on centres, as specified, and relative rotation R_i R_j^T,
# which does not depend on the alignment: three near-collinear centres fix its rotation poorly)
#   bash scripts/bench_poses.sh [out.csv] [max image size = 1600] [mapper = auto] [max features = 4096]
# mapper: auto (COLMAP, our few-view solver where it gives up), colmap, own (the few-view solver only)
# SPARSENVS_STRIP_EXIF=1: the photos without their metadata (re-encoded by ffmpeg), so that sfm has
# no EXIF focal and refines its guess, as for photos whose EXIF a messenger or an editor removed.
set -uo pipefail
cd "$(dirname "$0")/.."
out=${1:-bench/poses.csv}
size=${2:-1600}
mapper=${3:-auto}
features=${4:-4096}
data=${SPARSENVS_DATA:-../shared/data}
raw=$data/llff/fern/raw
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
mkdir -p "$(dirname "$out")"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mapfile -t photos < <(ls "$raw" | sort)
sets=()
for ((i = 0; i + 2 < ${#photos[@]}; i++)); do sets+=("${photos[i]} ${photos[i+1]} ${photos[i+2]}"); done
for ((i = 0; i + 1 < ${#photos[@]}; i += 2)); do sets+=("${photos[i]} ${photos[i+1]}"); done
[[ -s "$out" ]] || echo "set,photos,mapper,max_num_features,max_image_size,registered,max_rotation_deg,max_centre_percent,focal_percent,seconds,max_relative_rotation_deg" > "$out"
n=0
for set in "${sets[@]}"; do
  n=$((n + 1))
  rm -rf "$tmp/images" "$tmp/ws" && mkdir -p "$tmp/images"
  for p in $set; do
    if [[ "${SPARSENVS_STRIP_EXIF:-0}" == 1 ]]; then ffmpeg -loglevel error -y -i "$raw/$p" -map_metadata -1 -q:v 2 "$tmp/images/$p"
    else ln -s "$(cd "$raw" && pwd)/$p" "$tmp/images/$p"; fi
  done
  count=$(echo "$set" | wc -w)
  start=$(date +%s%N)
  if "$bin" sfm --images "$tmp/images" --workspace "$tmp/ws" --max-image-size "$size" --mapper "$mapper" --max-num-features "$features" > "$tmp/sfm.log" 2>&1 &&
     "$bin" normalize --workspace "$tmp/ws" > /dev/null 2>&1; then
    seconds=$(awk -v ns=$(( $(date +%s%N) - start )) 'BEGIN { printf "%.1f", ns / 1e9 }')
    "$bin" pose-error --workspace "$tmp/ws" --reference "$data/llff/fern/poses_bounds.npy" --names "$data/llff/fern/raw_names.txt" > "$tmp/err.csv"
    used=$(grep -o "^sfm: [a-z -]* registered" "$tmp/sfm.log" | sed 's/^sfm: //; s/ registered$//')
    awk -F, -v set="$n" -v photos="$set" -v count="$count" -v seconds="$seconds" -v config="$used,$features,$size" 'NR > 1 {
        if ($2 > rot) rot = $2; if ($3 > cen) cen = $3; foc = $4; if ($5 > rel) rel = $5 }
      END { printf "%s,%s,%s,%d/%d,%.3f,%.3f,%.3f,%.1f,%.3f\n", set, photos, config, NR - 1, count, rot, cen, foc, seconds, rel }' "$tmp/err.csv" >> "$out"
  else
    seconds=$(awk -v ns=$(( $(date +%s%N) - start )) 'BEGIN { printf "%.1f", ns / 1e9 }')
    registered=$(grep -o "placed [0-9]*/[0-9]*" "$tmp/sfm.log" | head -n1 | awk '{print $2}')
    printf "%s,%s,%s,%s,%s,%s,,,,%.1f,\n" "$n" "$set" "$mapper" "$features" "$size" "${registered:-0/$count}" "$seconds" >> "$out"
  fi
  tail -n1 "$out"
done
