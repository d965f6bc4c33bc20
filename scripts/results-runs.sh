#!/bin/bash
# The run set of docs/results.md, into the folder ROOT (default results/). Rerunning resumes
# whatever a killed call left unfinished. About 5 hours on 2 cores; two runs at a time, one
# thread each. Then: python3 scripts/results.py ROOT
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
aurora=${AURORA:-$here/target/release/aurora}
root=${1:-results}
mkdir -p "$root"
cd "$root"
for p in thesis thesis-code; do
  # Section 4.1: handcoded, genotype, incremental and pretrained ae at E = 500, 5 seeds.
  "$aurora" reproduce --seeds 5 --encoders ae --preset "$p" --out "$p" --jobs 2 --quiet
  # Section 4.2: the thesis-code LSTM, 3 seeds (its runs take 14 minutes each).
  "$aurora" reproduce --seeds 3 --encoders lstm-thesis-code --preset "$p" --out "$p-ltc" --jobs 2 --quiet
done
# The ae at E = 100 (5 seeds), and the 170x170 and 200-epoch attempts (3 seeds), both presets.
for s in e100 ltc-special ltc-e200; do
  "$aurora" sweep --config "$here/docs/results/$s.toml" --out "$s" --jobs 2 --threads 1 --quiet
done
