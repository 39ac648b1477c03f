#!/usr/bin/env bash
# Scores a checkpoint as the experiment is decided: the five validation photo collections
# (runs/photo_scenes/validation.txt, the 3-view protocol: every 8th photo a test view, its 3
# nearest sources), then fern and, with LEGO=1, lego's 25 views. The weights' own samples
# (--surface-samples 0 --surface-context 0), as the default's figures it is compared with were measured. Usage:
#   bash EVAL_COMMAND.sh CHECKPOINT OUT_FOLDER
# Writes OUT_FOLDER/<scene>/metrics.json and prints the collections' mean PSNR / SSIM.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
checkpoint=$1 out=$2
while read -r name; do
  [[ -f $out/$name/metrics.json ]] || "$bin" eval-llff --scene "runs/photo_scenes/$name" --checkpoint "$checkpoint" --surface-samples 0 --surface-context 0 \
    --out "$out/$name"
done < runs/photo_scenes/validation.txt
python3 - "$out" runs/photo_scenes/validation.txt <<'PY'
import json, sys
names = open(sys.argv[2]).read().split()
m = [json.load(open(f"{sys.argv[1]}/{n}/metrics.json")) for n in names]
for n, x in zip(names, m): print(f"{n}: {x['psnr']:.2f} / {x['ssim']:.3f}")
print(f"validation collections: mean {sum(x['psnr'] for x in m) / len(m):.2f} dB / SSIM {sum(x['ssim'] for x in m) / len(m):.3f}")
PY
[[ -f $out/fern/metrics.json ]] || "$bin" eval-llff --scene ../shared/data/llff/fern --checkpoint "$checkpoint" --surface-samples 0 --surface-context 0 --out "$out/fern"
if [[ ${LEGO:-0} == 1 && ! -f $out/lego/metrics.json ]]; then
  "$bin" eval-blender --scene ../shared/data/blender/lego --checkpoint "$checkpoint" --surface-samples 0 --surface-context 0 --out "$out/lego"
fi
