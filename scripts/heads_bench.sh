#!/usr/bin/env bash
# Head types side by side on `posereg synth-cache` features (issue 16,
# docs/heads.md): every representation fitted with the same solver on the
# same train / validation caches, scored once on a test cache, over SEEDS
# (each seed draws new rotations and noise and initialises the heads anew;
# the embedding of rotations into features is shared, as a feature network
# is).
#
#   scripts/heads_bench.sh [OUT_DIR]          (default posereg_heads_bench)
#
# Settings (environment variables, defaults in brackets):
#   POSEREG [build/posereg]  SEEDS ["1 2 3"]  SOLVER [ceres_lbfgs]
#   REPRESENTATIONS ["axis_angle quaternion 6d svd bins24 bins360 bin_delta24 matrix_fisher"]
#   CLASSES [car,chair,sofa]  TRAIN [1000] VAL [200] TEST [500] per class
#   FEATURE_DIM [128]  EMBEDDING_DIM [64]  NOISE [0.05]  HIDDEN [256,64]
#   WEIGHT_DECAY []       fit --weight_decay (candidates chosen per category
#                         on validation, e.g. 0.01,0.1,1,10); empty: none
#   FIT_ARGS []           more fit flags, e.g. the demo's
#                         "--stage1_iterations=50 --stage2_iterations=150"
#   TRAIN_CACHE VAL_CACHE TEST_CACHE []  existing caches (e.g. the demo's
#                         train_fc6.h5, val_fc6.h5, test_fc6.h5) instead of
#                         synth-cache ones: every seed fits on the same rows
#                         (the seed changes the heads' initialisation and
#                         order); a flip-augmented test cache is evaluated
#                         on its direct rows (posereg eval)
# Every step is skipped when its output exists: rerun to resume. Rows go to
# OUT_DIR/runs.csv (with each fit's wall time and the heads' parameter
# count) and the table to OUT_DIR/heads.md (tools/ablation_table.py).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="${1:-posereg_heads_bench}"
POSEREG="${POSEREG:-$ROOT/build/posereg}"
SEEDS="${SEEDS:-1 2 3}"
SOLVER="${SOLVER:-ceres_lbfgs}"
REPRESENTATIONS="${REPRESENTATIONS:-axis_angle quaternion 6d svd bins24 bins360 bin_delta24 matrix_fisher}"
CLASSES="${CLASSES:-car,chair,sofa}"
TRAIN="${TRAIN:-1000}"; VAL="${VAL:-200}"; TEST="${TEST:-500}"
FEATURE_DIM="${FEATURE_DIM:-128}"; EMBEDDING_DIM="${EMBEDDING_DIM:-64}"
NOISE="${NOISE:-0.05}"; HIDDEN="${HIDDEN:-256,64}"
[ -x "$POSEREG" ] || { echo "heads_bench.sh: $POSEREG not found (run scripts/build.sh)" >&2; exit 1; }
mkdir -p "$OUT"
RUNS="$OUT/runs.csv"
[ -f "$RUNS" ] || echo "experiment,variant,seed,results,seconds,parameters" > "$RUNS"
WEIGHT_DECAY="${WEIGHT_DECAY:-}"
TRAIN_CACHE="${TRAIN_CACHE:-}"; VAL_CACHE="${VAL_CACHE:-}"; TEST_CACHE="${TEST_CACHE:-}"
if [ -n "$TRAIN_CACHE$VAL_CACHE$TEST_CACHE" ]; then
  for c in "$TRAIN_CACHE" "$VAL_CACHE" "$TEST_CACHE"; do
    [ -f "$c" ] || { echo "heads_bench.sh: TRAIN_CACHE, VAL_CACHE and TEST_CACHE must all name caches ('$c' is not a file)" >&2; exit 1; }
  done
fi
decay=(); [ -n "$WEIGHT_DECAY" ] && decay=(--weight_decay="$WEIGHT_DECAY")
read -r -a fit_args <<< "${FIT_ARGS:-}"
cache() {  # file per_class sample_seed
  [ -n "$TRAIN_CACHE" ] && return
  [ -f "$OUT/$1" ] || "$POSEREG" synth-cache --out="$OUT/$1" --class_names="$CLASSES" \
    --samples_per_class="$2" --feature_dim="$FEATURE_DIM" --embedding_dim="$EMBEDDING_DIM" \
    --noise_sigma="$NOISE" --embedding_seed=1 --sample_seed="$3" --quiet
}
for seed in $SEEDS; do
  cache "train_$seed.h5" "$TRAIN" $((100 * seed))
  cache "val_$seed.h5" "$VAL" $((100 * seed + 1))
  cache "test_$seed.h5" "$TEST" $((100 * seed + 2))
  train="${TRAIN_CACHE:-$OUT/train_$seed.h5}"
  val="${VAL_CACHE:-$OUT/val_$seed.h5}"
  test="${TEST_CACHE:-$OUT/test_$seed.h5}"
  for rep in $REPRESENTATIONS; do
    dir="$OUT/runs/$rep/seed$seed"
    mkdir -p "$dir"
    if [ ! -f "$dir/heads.h5" ]; then
      echo "[heads_bench] $SOLVER $rep seed $seed"
      start=$(date +%s%N)
      "$POSEREG" fit --cache="$train" --val_cache="$val" "${decay[@]}" "${fit_args[@]}" \
        --solver="$SOLVER" --representation="$rep" --hidden="$HIDDEN" --seed="$seed" \
        --out="$dir/heads.h5" --quiet > "$dir/fit.log"
      ms=$(( ($(date +%s%N) - start) / 1000000 ))
      printf '%d.%03d\n' $((ms / 1000)) $((ms % 1000)) > "$dir/seconds"
    fi
    [ -f "$dir/eval/results.json" ] || "$POSEREG" eval --heads="$dir/heads.h5" \
      --cache="$test" --out="$dir/eval" --quiet > /dev/null
    params=$(/usr/bin/python3 -c "
import h5py, sys
f = h5py.File(sys.argv[1], 'r')
sizes = []
f['heads'].visititems(lambda n, o: sizes.append(o.size)
                      if isinstance(o, h5py.Dataset) and '/parameters/' in '/' + n else None)
print(sum(sizes) // len(f['heads']))" "$dir/heads.h5")
    grep -q "^head,$rep,$seed," "$RUNS" || \
      echo "head,$rep,$seed,$dir/eval/results.json,$(cat "$dir/seconds"),$params" >> "$RUNS"
  done
done
COMMIT="$(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo unknown)"
/usr/bin/python3 "$ROOT/tools/ablation_table.py" --runs="$RUNS" --commit="$COMMIT" \
  --settings="$(if [ -n "$TRAIN_CACHE" ]; then echo "caches $TRAIN_CACHE / $VAL_CACHE / $TEST_CACHE"; else echo "synth-cache: classes $CLASSES, $TRAIN train / $VAL validation / $TEST test rows per class, features $FEATURE_DIM (embedding $EMBEDDING_DIM, noise $NOISE), PASCAL3D+-like viewpoints"; fi); head $HIDDEN, solver $SOLVER with the best validation iterate, weight decay ${WEIGHT_DECAY:-none}${FIT_ARGS:+, $FIT_ARGS}; seeds $SEEDS" \
  --per_category --out="$OUT/heads.md"
echo "[heads_bench] done: $OUT/heads.md"
