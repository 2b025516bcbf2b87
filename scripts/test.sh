#!/usr/bin/env bash
# The README's test command: install dependencies, build, run every test.
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
scripts/build.sh "$@"
cd build
# ctest runs nproc tests at once, each with nproc OpenMP threads; libgomp's
# default spin-waiting then stalls them all (two concurrent SGD fit tests on
# 2 cores: 12.8 s, 3.2 s passive; 1.6-2.4 s each alone). Results do not
# depend on the policy; a policy set by the caller is kept.
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-passive}"
ctest --output-on-failure --parallel "$(nproc)" --timeout 900
echo "scripts/test.sh: install + build + tests took $(( $(date +%s) - start )) s"
