#!/usr/bin/env bash
# Scores a checkpoint as the experiment is decided: the five validation photo collections
# (runs/photo_scenes/validation.txt, the 3-view protocol: every 8th photo a test view, its 3
# nearest sources), then fern and, with LEGO=1, lego's 25 views. The weights' own samples
# (--surface-samples 0 --surface-context 0), as the default's figures it is compared with were measured. Usage:
#   bash EVAL_COMMAND.sh CHECKPOINT OUT_FOLDER
# Writes OUT_FOLDER/<scene>/metrics.json and prints the collections' mean PSNR / SSIM. A validation
# collection that `prepare` refused on this machine (COLMAP's models can differ between machines)
# is left out with a notice, and the mean says over how many it is.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
checkpoint=$1 out=$2
while read -r name; do
  if [[ ! -f runs/photo_scenes/$name/poses_bounds.npy ]]; then
    echo "EVAL_COMMAND: $name: not prepared here (runs/photo_scenes/reports/$name.json says why); left out" >&2
    continue
  fi
  [[ -f $out/$name/metrics.json ]] || "$bin" eval-llff --scene "runs/photo_scenes/$name" --checkpoint "$checkpoint" --surface-samples 0 --surface-context 0 \
    --out "$out/$name"
done < runs/photo_scenes/validation.txt
python3 - "$out" runs/photo_scenes/validation.txt <<'PY'
import json, os, sys
names = [n for n in open(sys.argv[2]).read().split() if os.path.exists(f"{sys.argv[1]}/{n}/metrics.json")]
m = [json.load(open(f"{sys.argv[1]}/{n}/metrics.json")) for n in names]
for n, x in zip(names, m): print(f"{n}: {x['psnr']:.2f} / {x['ssim']:.3f}")
print(f"validation collections ({len(m)}): mean {sum(x['psnr'] for x in m) / len(m):.2f} dB / SSIM {sum(x['ssim'] for x in m) / len(m):.3f}")
PY
[[ -f $out/fern/metrics.json ]] || "$bin" eval-llff --scene ../shared/data/llff/fern --checkpoint "$checkpoint" --surface-samples 0 --surface-context 0 --out "$out/fern"
if [[ ${LEGO:-0} == 1 && ! -f $out/lego/metrics.json ]]; then
  "$bin" eval-blender --scene ../shared/data/blender/lego --checkpoint "$checkpoint" --surface-samples 0 --surface-context 0 --out "$out/lego"
fi
