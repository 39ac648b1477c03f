#!/usr/bin/env bash
# Scores weights on object scenes whose models no training run has seen: furniture object scenes
# 100-109 (`synth --first 100`; the furniture branches trained on scenes 0-99), the first two test
# views of each, in the fast configuration (half-resolution rays, 16 + 16 samples). Needs the
# furniture catalogues (`bash scripts/setup.sh --training`). Prints the mean PSNR / SSIM over the views.
#   bash scripts/research/eval_held_out_objects.sh CHECKPOINT OUT [SCENES = 10] [VIEWS = 2]
set -euo pipefail
cd "$(dirname "$0")/../.."
checkpoint=${1:?usage: eval_held_out_objects.sh CHECKPOINT OUT [SCENES] [VIEWS]}
out=${2:?usage: eval_held_out_objects.sh CHECKPOINT OUT [SCENES] [VIEWS]}
scenes=${3:-10}
views=${4:-2}
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
data=runs/held_out_objects
mkdir -p "$out"
"$bin" synth --source furniture --kind object --first 100 --count "$scenes" --seed 0 --out "$data" > /dev/null
for ((i = 100; i < 100 + scenes; ++i)); do
  "$bin" eval-blender --scene "$data/object_0$i" --max-views "$views" --checkpoint "$checkpoint" \
    --render-scale 0.5 --coarse-samples 16 --fine-samples 16 --out "$out/object_0$i" > "$out/object_0$i.log"
done
python3 - "$out" <<'PY'
import csv, glob, sys
rows = [r for f in sorted(glob.glob(sys.argv[1] + "/object_*/per_view.csv")) for r in csv.DictReader(open(f))]
psnr = [float(r["psnr"]) for r in rows]
ssim = [float(r["ssim"]) for r in rows]
print("held-out objects: %d views, PSNR %.2f dB, SSIM %.3f" % (len(rows), sum(psnr) / len(psnr), sum(ssim) / len(ssim)))
PY
