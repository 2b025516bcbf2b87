#!/bin/bash
# How `posereg fit` scales: time per epoch (adam, sgd) or per iteration and
# per gradient evaluation (ceres_lbfgs, ceres_lm), and the process's peak
# memory (max RSS from /usr/bin/time), against the number of training
# samples N of one category and against the head width.
#
#   bench/run_scaling.sh [BUILD_DIR] [OUT_DIR] [NS] [WIDTHS] [SOLVERS] [N_HIDDEN]
#     NS       training sizes for the N sweep (default "1000 10000 100000"),
#              on 4096-d features with the head N_HIDDEN (default 1024,250:
#              the paper's 4096,500 is 4x the work per sample, too slow for
#              N = 100k on a shared 2-core machine; feature memory does not
#              depend on the head)
#     WIDTHS   heads for the width sweep at N = 10000 (default
#              "256,64 1024,250 4096,500")
#     SOLVERS  default "adam sgd ceres_lbfgs ceres_lm"
#
# Every run is short (1 + 1 epochs; 2 + 2 L-BFGS iterations; one LM round of
# 2 LM iterations and 1 L-BFGS iteration, then the final LM solve), without
# a validation cache, so that the times are those of the solver's own work.
# One JSON line per run on stdout (and OUT_DIR/scaling.jsonl), with the
# machine load before and after it: other jobs share the CPU.
#
# What the memory numbers mean: `fit` reads the whole cache into memory
# (ReadFeatureCache), N D 4 bytes of features; a category's rows are used in
# place when they are consecutive, as in a cache written class by class, and
# copied otherwise (GatherClass; the figures in docs/solvers.md were taken
# before that change, with the copy, about 2 N D 4 bytes). A solver's own
# working memory comes on top. See docs/solvers.md.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BUILD="${1:-$ROOT/build}"
OUT="${2:-/tmp/posereg_scaling}"
NS="${3:-1000 10000 100000}"
WIDTHS="${4:-256,64 1024,250 4096,500}"
SOLVERS="${5:-adam sgd ceres_lbfgs ceres_lm}"
N_HIDDEN="${6:-1024,250}"
POSEREG="$BUILD/posereg"
DIM=4096
mkdir -p "$OUT"
: > "$OUT/scaling.jsonl"

load() { cut -d' ' -f1-3 /proc/loadavg; }

cache_for() {  # N -> path (made once)
  local n=$1 path="$OUT/train_$1.h5"
  if [ ! -f "$path" ]; then
    "$POSEREG" synth-cache --out="$path" --class_names=car --samples_per_class="$n" \
      --feature_dim=$DIM --embedding_dim=64 --noise_sigma=0.05 --sample_seed="$n" >&2
  fi
  echo "$path"
}

solver_flags() {
  case "$1" in
    adam | sgd) echo "--solver=$1 --stage1_epochs=1 --stage2_epochs=1 --batch_size=64" ;;
    ceres_lbfgs) echo "--solver=ceres_lbfgs --stage1_iterations=2 --stage2_iterations=2" ;;
    ceres_lm) echo "--solver=ceres_lm --stage1_iterations=1 --lm_rounds=1 --lm_iterations=2 --lm_lbfgs_iterations=1" ;;
  esac
}

run_one() {  # N HIDDEN SOLVER
  local n=$1 hidden=$2 solver=$3
  local cache dir
  cache=$(cache_for "$n")
  dir="$OUT/run_${solver}_${n}_${hidden//,/x}"
  rm -rf "$dir" && mkdir -p "$dir"
  local before after
  before=$(load)
  # shellcheck disable=SC2046
  /usr/bin/time -f "%M %e" -o "$dir/time.txt" "$POSEREG" fit --cache="$cache" \
    --hidden="$hidden" --out="$dir/heads.h5" --log_csv="$dir/log.csv" \
    --checkpoint_dir="$dir/ckpt" --log_every=1 $(solver_flags "$solver") \
    > "$dir/fit.log" 2>&1 || { echo "fit failed: $dir/fit.log" >&2; tail -3 "$dir/fit.log" >&2; return 0; }
  after=$(load)
  read -r rss_kb wall < "$dir/time.txt"
  /usr/bin/python3 - "$dir/log.csv" "$n" "$hidden" "$solver" "$rss_kb" "$wall" "$before" "$after" \
    "$DIM" <<'EOF' | tee -a "$OUT/scaling.jsonl"
import csv, json, sys
log, n, hidden, solver, rss_kb, wall, before, after, dim = sys.argv[1:]
rows = list(csv.DictReader(open(log)))
init = [r for r in rows if r["stage"] == "init"][0]
work = [r for r in rows if r["stage"] != "init"]
t0, t1 = float(init["wall_seconds"]), float(work[-1]["wall_seconds"])
evals = int(work[-1]["gradient_evaluations"])
n = int(n)
widths = [int(h) for h in hidden.split(",")]
params, d = 0, int(dim)
for h in widths:
    params += d * h + h + 2 * h  # fc + BatchNorm gamma/beta
    d = h
params += d * 3 + 3
out = {"bench": "fit_scaling", "solver": solver, "n": n, "hidden": hidden,
       "parameters": params, "feature_mb": round(n * int(dim) * 4 / 2**20, 1),
       "init_seconds": round(t0, 3), "work_seconds": round(t1 - t0, 3),
       "units": len(work), "gradient_evaluations": evals,
       "peak_rss_mb": round(int(rss_kb) / 1024, 1), "process_seconds": float(wall),
       "load_before": before, "load_after": after}
if solver in ("adam", "sgd"):
    out["seconds_per_epoch"] = round((t1 - t0) / len(work), 3)
    out["us_per_sample"] = round((t1 - t0) / len(work) / n * 1e6, 2)
else:
    out["seconds_per_iteration"] = round((t1 - t0) / len(work), 3)
    out["seconds_per_evaluation"] = round((t1 - t0) / max(evals, 1), 3)
print(json.dumps(out), flush=True)
EOF
}

# COMMIT: the commit BUILD_DIR was built from (default: this checkout's HEAD).
COMMIT="${COMMIT:-$(git -C "$ROOT" rev-parse --short HEAD)}"
echo "{\"bench\":\"machine\",\"load\":\"$(load)\",\"cores\":$(nproc),\"commit\":\"$COMMIT\"}" \
  | tee -a "$OUT/scaling.jsonl"
for n in $NS; do
  for solver in $SOLVERS; do run_one "$n" "$N_HIDDEN" "$solver"; done
done
for hidden in $WIDTHS; do
  [ "$hidden" = "$N_HIDDEN" ] && [[ " $NS " == *" 10000 "* ]] && continue  # done above
  for solver in $SOLVERS; do run_one 10000 "$hidden" "$solver"; done
done
