#!/usr/bin/env bash
# Evaluates the committed results/hopper-small policies beyond the paper's grid (issue 13): the M2TD3/RRLS
# Hopper sets (1-, 2- and 3-D) and the noise suite, into results/hopper-small/beyond/, then draws its report.
# Each run's policies and records are copied (config.json, policy.json, done.json, *.onnx; no training files),
# so that this folder is a study directory `rap report` reads on its own. Re-running redoes the evaluations.
set -euo pipefail
cd "$(dirname "$0")/../../.."
source_dir=results/hopper-small
out_dir=$source_dir/beyond
threads=${THREADS:-2}
for run in "$source_dir"/runs/hopper/*/seed*; do
  dest="$out_dir/${run#"$source_dir"/}"
  mkdir -p "$dest"
  cp "$run"/config.json "$run"/policy.json "$run"/done.json "$run"/*.onnx "$dest"/
  for set in m2td3-1d m2td3-2d m2td3-3d; do
    rap eval "$dest" --suite uncertainty --set "$set" --episodes 5 --stochastic --physics-threads "$threads" --quiet
  done
  rap eval "$dest" --suite noise --episodes 10 --stochastic --physics-threads "$threads" --quiet
done
rap report "$out_dir"
