#!/usr/bin/env bash
# The splat fine-tune (finetune --method splats) against the network alone under the sparse-input
# protocol: each scene imported, its sources fixed as eval-llff / eval-blender --protocol sparse3
# fixes them (LLFF: round(linspace(0, n - 1, 3)) of the non-test views; Blender: train frames 26,
# 86, 2), every other non-test view set aside; the test views rendered by the network, then by the
# splats after each step count (--keep finetuned, so that the splats are scored even where their
# check keeps the network; the check's verdict is a column). Writes OUT/splats.csv.
#   bash scripts/bench_splats.sh OUT "STEPS..." SCENE...     (e.g. OUT "1000" ../shared/data/llff/fern)
# Environment: SPARSENVS (binary), MAX_TEST (test views kept per scene, default 8), SPLAT_ARGS (more
# finetune options, e.g. "--splat-depth-weight 0.1").
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: bench_splats.sh OUT \"STEPS...\" SCENE..."
out=${1:?$usage} steps=${2:?$usage}
shift 2
[[ $# -gt 0 ]] || { echo "$usage" >&2; exit 2; }
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
max_test=${MAX_TEST:-8}
mkdir -p "$out"
csv="$out/splats.csv"
[[ -f $csv ]] || echo "scene,steps,test_views,psnr,ssim,seconds_per_view,kept,check_splats_psnr,check_network_psnr,splats,seed_seconds,seconds_per_1k_steps,fit_threads" > "$csv"
for scene in "$@"; do
  name=$(basename "$scene")
  ws="$out/ws_$name"
  rm -rf "$ws"
  if [[ -f $scene/poses_bounds.npy ]]; then
    factor=1
    [[ -d $scene/images_8 ]] && factor=8
    "$bin" import-llff --scene "$scene" --factor "$factor" --workspace "$ws" >/dev/null
    kind=llff
  else
    "$bin" import-blender --scene "$scene" --workspace "$ws" >/dev/null
    kind=blender
  fi
  python3 - "$ws/scene/cameras.json" "$kind" "$max_test" <<'PY'
import json, sys
path, kind, max_test = sys.argv[1], sys.argv[2], int(sys.argv[3])
j = json.load(open(path))
views = j["views"]
test = [i for i, v in enumerate(views) if v["split"] == "test"]
cand = [i for i, v in enumerate(views) if v["split"] != "test"]
if kind == "blender" and len(cand) > 86:
    pick = [cand[k] for k in (26, 86, 2)]
else:
    n = len(cand)
    pick = [cand[round(k * (n - 1) / 2)] for k in range(3)]
for i in cand: views[i]["split"] = "train" if i in pick else "val"
for i in test[max_test:]: views[i]["split"] = "val"
tmp = path + ".tmp"
json.dump(j, open(tmp, "w"), indent=1)
import os; os.replace(tmp, path)
print("sources", [views[i]["name"] for i in pick], "targets", min(len(test), max_test))
PY
  "$bin" infer --workspace "$ws" >/dev/null
  row() {  # steps kept check_s check_n splats seed per1k
    python3 - "$ws" "$name" "$@" <<'PY' >> "$csv"
import json, sys
ws, name, steps, kept, cs, cn, splats, seed, per1k = sys.argv[1:]
m = json.load(open(ws + "/metrics/metrics.json"))
s = json.load(open(ws + "/renders/stills.json"))
spv = sum(v["seconds"] for v in s["views"]) / len(s["views"])
import os
print(f"{name},{steps},{m['views']},{m['psnr']:.4f},{m['ssim']:.4f},{spv:.3f},{kept},{cs},{cn},{splats},{seed},{per1k},{os.cpu_count()}")
PY
  }
  "$bin" render --workspace "$ws" --path-frames 0 >/dev/null
  "$bin" eval --workspace "$ws" >/dev/null
  row 0 network "" "" 0 0 0
  for s in $steps; do
    # shellcheck disable=SC2086  # SPLAT_ARGS is a list of options
    "$bin" finetune --workspace "$ws" --method splats --steps "$s" --keep finetuned ${SPLAT_ARGS:-} > "$ws/finetune_$s.log" 2>&1
    read -r kept cs cn splats seed per1k < <(python3 - "$ws/manifest.json" <<'PY'
import json, sys
p = json.load(open(sys.argv[1]))["stages"]["finetune"]["params"]
c = p.get("check", {})
# --keep finetuned overrides the verdict: recompute it from the check's own figures and margin
verdict = "splats" if c.get("splats_psnr", 0) >= c.get("network_psnr", 0) + c.get("margin", 0) else "network"
print(verdict, round(c.get("splats_psnr", 0), 4), round(c.get("network_psnr", 0), 4), p["splats"], round(p["seed_seconds"], 1), round(p.get("seconds_per_1k_steps", 0), 1))
PY
)
    "$bin" render --workspace "$ws" --path-frames 0 >/dev/null
    "$bin" eval --workspace "$ws" >/dev/null
    row "$s" "$kept" "$cs" "$cn" "$splats" "$seed" "$per1k"
  done
  tail -n $(( $(wc -w <<< "$steps") + 1 )) "$csv"
done
