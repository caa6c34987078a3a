#!/bin/sh
# Regenerate the sample data of the README quick start (run from the repository root).
set -eu
cd "$(dirname "$0")/.."
axxb simulate --seed 7 --n 50 --out sample_data
