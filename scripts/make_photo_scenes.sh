#!/usr/bin/env bash
# Prepares every photo collection of <data>/photos (MANIFEST.tsv) into an LLFF scene with
# `sparsenvs prepare`: runs/photo_scenes/<name>/ for the accepted ones, a report per collection in
# runs/photo_scenes/reports/<name>.json (prepared, refused, or the error line for bad input), and
# the table runs/photo_scenes/scenes.tsv, and the validation split (validation.txt, training.txt:
# fixed, see below). Resumable: a collection with a report is skipped (delete
# its report to redo it).
#   bash scripts/make_photo_scenes.sh [data]        (default: ../shared/data)
set -euo pipefail
cd "$(dirname "$0")/.."
data=${1:-../shared/data}
bin=${SPARSENVS:-build/pipeline/cli/sparsenvs}
out=runs/photo_scenes
manifest="$data/photos/MANIFEST.tsv"
[[ -f $manifest ]] || { echo "make_photo_scenes: $manifest: missing (the photo collections are not there)" >&2; exit 1; }
mkdir -p "$out/reports"
start=$(date +%s)
tail -n +2 "$manifest" | cut -f 1 | while read -r name; do
  report="$out/reports/$name.json"
  [[ -f $report ]] && continue
  echo "== $name"
  rm -rf "$out/$name".tmp-*  # what a killed run left staged
  if ! "$bin" prepare --images "$data/photos/$name/images" --out "$out/$name" --report "$report" 2> "$out/reports/$name.err"; then
    # Bad input ends before prepare writes a report: the error line is the report.
    if [[ ! -f $report ]]; then
      python3 -c 'import json,sys; print(json.dumps({"status": "error", "refused": sys.argv[2], "images": sys.argv[1]}))' \
        "$data/photos/$name/images" "$(grep -v 'notice:' "$out/reports/$name.err" | tail -n 1)" > "$report.tmp" && mv "$report.tmp" "$report"
    fi
  fi
  grep -v 'notice:' "$out/reports/$name.err" >&2 || true
  rm -f "$out/reports/$name.err"
done
python3 - "$out" "$manifest" <<'EOF'
import json, os, sys
out = sys.argv[1]
rows = []
for f in sorted(os.listdir(os.path.join(out, "reports"))):
    if not f.endswith(".json"): continue
    r = json.load(open(os.path.join(out, "reports", f)))
    rows.append([f[:-5], r["status"], str(r.get("registered", "")), str(r.get("photos", "")),
                 "%.3f" % r["mean_reprojection_error_px"] if "mean_reprojection_error_px" in r else "",
                 str(r.get("points", "")), r.get("kind", ""), "%.1f" % r["seconds"] if "seconds" in r else "", r.get("refused", "")])
with open(os.path.join(out, "scenes.tsv.tmp"), "w") as t:
    t.write("name\tstatus\tregistered\tphotos\treprojection_px\tpoints\tkind\tseconds\treason\n")
    for row in rows: t.write("\t".join(row) + "\n")
os.replace(os.path.join(out, "scenes.tsv.tmp"), os.path.join(out, "scenes.tsv"))
# The validation split, never trained on. It was chosen by rule before any training on these
# scenes: of the 17 collections prepare accepted then (COLMAP's defaults only), in MANIFEST order,
# the ones at positions floor(k * 17 / 5), k = 0..4. It stays fixed: collections accepted later (a
# second attempt's settings) are training scenes, so that no score moves between splits.
validation = ["ethiopian_head", "stitch", "drone_city", "spaceship_toy", "tabletop_cards"]
order = [line.split("\t")[0] for line in open(sys.argv[2]).read().splitlines()[1:]]
status = {row[0]: row[1] for row in rows}
prepared = [name for name in order if status.get(name) == "prepared"]
for name, names in (("validation", validation), ("training", [n for n in prepared if n not in validation])):
    with open(os.path.join(out, name + ".txt.tmp"), "w") as t:
        t.write("".join(n + "\n" for n in names))
    os.replace(os.path.join(out, name + ".txt.tmp"), os.path.join(out, name + ".txt"))
print("make_photo_scenes: validation scenes (never trained on): " + " ".join(validation))
print("make_photo_scenes: %d prepared, %d refused, %d errors; table %s/scenes.tsv" % (
    sum(r[1] == "prepared" for r in rows), sum(r[1] == "refused" for r in rows), sum(r[1] == "error" for r in rows), out))
EOF
echo "make_photo_scenes: $(( $(date +%s) - start )) s this run"
