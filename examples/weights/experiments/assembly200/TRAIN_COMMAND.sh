#!/usr/bin/env bash
# The default weights before these (default/assembly.ckpt: 6000 steps with 60 procedural assemblies
# among the scenes) trained on with 200 of them (seeds 0-199, generated into runs/assembly200; the
# first 60 are the ones assembly.ckpt saw). The question: do more assemblies move the held-out object
# scenes and lego further, where the first 60 moved them by 0.42 and 0.22 dB? The recipe of
# assembly_branch.sh again (fresh Adam, the rate from 1e-4 to 5e-5 over 6000 steps). Rerunning it
# resumes where its checkpoint stopped; its step 6000 was the default until pixels400_schedule (the
# same run over the assemblies at 400x400) replaced it; STEPS sets the step to stop at (unbounded
# unless set).
set -euo pipefail
cd "$(dirname "$0")/../../../.."
exec bash examples/weights/experiments/assembly_branch.sh 200 runs/assembly200 \
  examples/weights/experiments/assembly200 examples/weights/default/assembly.ckpt
