#!/usr/bin/env bash
# Rebuild the shipped examples and the README's screenshots of each view.
#   bash results/examples/make.sh            (from the repository root, with .venv installed)
# The recordings come from the committed run results/reward-transfer-quick-torso-6seeds (seed 0:
# its reward learned in Custom-Ant, its SAC retrained on that reward in Disabled-Ant). Screenshots
# are taken by the native Rerun viewer under Xvfb with Mesa's software Vulkan driver
# (Debian: apt-get install -y xvfb mesa-vulkan-drivers); without xvfb-run they are skipped.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=results/examples
run=results/reward-transfer-quick-torso-6seeds
py=.venv/bin/python
registry=$(mktemp -d)
export TRANSFER_REWARDS_DIR=$registry OMP_NUM_THREADS=1
trap 'rm -rf "$registry"' EXIT

reward=$($py -m rewards import "$run/reward_artifacts/reward_transfer-CustomAnt-v0-seed0" | awk '{print $3}')
$py -m transfer.record assets/experts/custom_ant/policy --env custom_ant \
  --reward "$reward" --out "$out/expert-custom_ant.mcap"
$py -m transfer.record "$run/stages/2_sac_learned_reward/policies/seed-0" --env disabled_ant \
  --reward "$reward" --out "$out/transferred-disabled_ant.mcap"
$py -m transfer.view "$out/expert-custom_ant.mcap" --compare "$out/transferred-disabled_ant.mcap" \
  --save "$out/view.rrd"
$py -m transfer.heatmap --reward "$reward" --save "$out/heatmap-seed0.rrd"
# inspect writes its tables into the run folder; keep the committed ones
cp "$run/inspect.json" "$run/inspect.md" "$registry/"
$py -m transfer.inspect "$run" --member 0 --rrd "$out/inspect-seed0.rrd"
cp "$registry/inspect.json" "$registry/inspect.md" "$run/"
# a run's own heatmaps.rrd (the reward forming, by irl_iteration): a smoke-budget run, for the layout
smoke=$(mktemp -d)
$py -m transfer.reward --budget smoke --seeds 0 --out "$smoke/run" --no-progress > /dev/null
cp "$smoke/run/stages/1_ml_irl_source/heatmaps.rrd" "$out/run-heatmaps-smoke.rrd"
rm -rf "$smoke"

command -v xvfb-run > /dev/null || { echo "no xvfb-run: screenshots skipped"; exit 0; }
mkdir -p "$out/screenshots"
shoot() {  # the pointer of a 3200x2000 screen sits outside the 1400x900 window: no hover pop-ups
  xvfb-run -a -s "-screen 0 3200x2000x24" .venv/bin/rerun --renderer vulkan --window-size 1400x900 \
    "$1" --screenshot-to "$out/screenshots/$2.png" > /dev/null 2>&1
  # the viewer renders at twice the window's size: half of it, in 256 colours, reads the same
  $py -c "from PIL import Image; p='$out/screenshots/$2.png'; i=Image.open(p).convert('RGB'); i.resize((i.width // 2, i.height // 2), Image.LANCZOS).quantize(256, method=Image.Quantize.FASTOCTREE).save(p, optimize=True)"
  echo "$out/screenshots/$2.png"
}
shoot "$out/view.rrd" view
shoot "$out/transferred-disabled_ant.mcap" mcap
shoot "$out/heatmap-seed0.rrd" heatmap
shoot "$out/inspect-seed0.rrd" inspect
shoot "$out/run-heatmaps-smoke.rrd" run-heatmaps
