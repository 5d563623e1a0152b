#!/usr/bin/env bash
# Regenerate the README's figures: run the shipped studies and copy their headline plots.
# Usage: bash docs/make_figures.sh   (from the repository root, with nestedctl installed)
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
nestedctl sweep configs/table2.yaml -q                      # results/table2/ (committed)
for study in tsv-tradeoff model-mismatch lugre robustness; do
  nestedctl sweep "configs/$study.yaml" --out "$tmp/$study" -q
done
nestedctl simulate configs/fig4.yaml --out "$tmp/fig4" -q
nestedctl simulate configs/fig5.yaml --out "$tmp/fig5" -q
nestedctl simulate configs/fig8.yaml --out "$tmp/fig8" -q
nestedctl sweep configs/sampling.yaml -q                    # results/sampling/ (committed)
nestedctl sweep configs/belt-resonance.yaml -q              # results/belt-resonance/ (committed)
nestedctl simulate configs/step.yaml --out "$tmp/step" -q
nestedctl friction configs/table2.yaml --out docs/figures/friction.png
cp "$tmp/tsv-tradeoff/bandwidth.png" docs/figures/tsv-tradeoff.png
cp "$tmp/model-mismatch/bandwidth.png" docs/figures/model-mismatch.png
cp "$tmp/lugre/merit.png" docs/figures/lugre-merit.png
cp "$tmp/robustness/robustness.png" docs/figures/robustness.png
cp "$tmp/fig4/standard_f0.5Hz.png" docs/figures/fig4.png
cp "$tmp/fig5/standard_f0.5Hz.png" docs/figures/fig5.png
cp "$tmp/fig8/nested-observer_f0.5Hz.png" docs/figures/fig8.png
cp "$tmp/step/responses.png" docs/figures/step-responses.png
echo "figures written to docs/figures/"
