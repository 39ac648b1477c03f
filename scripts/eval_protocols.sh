#!/usr/bin/env bash
# Scores weights on the validation scenes under the three source protocols (eval-llff /
# eval-blender --protocol nearest3 | sparse3 | sparse2) and writes OUT/protocols.csv (scene,
# protocol, views, psnr, ssim) with the per-scene metrics.json beside it. The validation scenes:
# beer (a real scene held out of every training run's batches) and procedural scenes with seeds no
# training run draws (100-102 of each kind, written to runs/synth_heldout/ when missing). The
# evaluation scenes (fern, lego) are not among them: decisions are made here, figures reported there.
#   bash scripts/eval_protocols.sh CHECKPOINT OUT [protocols = "sparse3 sparse2 nearest3"] [eval arguments]
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: eval_protocols.sh CHECKPOINT OUT [protocols] [eval arguments]"
checkpoint=${1:?$usage} out=${2:?$usage}
protocols=${3:-sparse3 sparse2 nearest3}
shift $(($# < 3 ? $# : 3))
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
data=${SPARSENVS_DATA:-../shared/data}
heldout=runs/synth_heldout
bash scripts/make_synth_data.sh 103 "$heldout" "forward object assembly" 100 >/dev/null
scenes=("$data/train/beer" "$heldout"/synth_*)
mkdir -p "$out"
echo "scene,protocol,views,psnr,ssim" > "$out/protocols.csv.tmp"
for scene in "${scenes[@]}"; do
  name=$(basename "$scene")
  command=eval-llff
  [[ -f $scene/poses_bounds.npy ]] || command=eval-blender
  for protocol in $protocols; do
    dir="$out/${name}_$protocol"
    "$bin" "$command" --scene "$scene" --protocol "$protocol" --checkpoint "$checkpoint" --out "$dir" "$@" >/dev/null
    python3 -c "import json,sys; m=json.load(open(sys.argv[1])); print(f\"{sys.argv[2]},{sys.argv[3]},{m['views']},{m['psnr']:.4f},{m['ssim']:.4f}\")" \
      "$dir/metrics.json" "$name" "$protocol" >> "$out/protocols.csv.tmp"
  done
done
mv "$out/protocols.csv.tmp" "$out/protocols.csv"
# Means per protocol over the scenes.
python3 - "$out/protocols.csv" <<'PY'
import csv, sys, collections
rows = list(csv.DictReader(open(sys.argv[1])))
by = collections.defaultdict(list)
for r in rows: by[r["protocol"]].append(r)
for p, rs in by.items():
    print(f"{p}: {len(rs)} scenes, PSNR {sum(float(r['psnr']) for r in rs) / len(rs):.2f}, SSIM {sum(float(r['ssim']) for r in rs) / len(rs):.3f}")
PY
