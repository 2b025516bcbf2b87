#!/usr/bin/env bash
# The paper's ablations on the synthetic benchmark (issues 7 and 15,
# docs/ablation.md), at the demo's defaults (apps/demo_command.cc):
#   representation  the baseline's vs axis-angle, quaternion, 6D, SVD, bin + delta
#   feature layer   fc6 vs fc7 vs pool5
#   loss            MSE then geodesic vs MSE only vs geodesic only
#   training data   both sets vs the real-like set vs the uniform set
#   fine-tuning     before vs after
#   solver          Ceres L-BFGS vs Adam
#   test-time aug.  none vs flip fusion
# Every variant differs from one baseline (the demo's Ceres row: fc6,
# REPRESENTATION, MSE then geodesic, both training sets with flips, ceres_lbfgs
# with a per-category weight decay chosen on validation, the best validation
# iterate kept) in one setting and is run with each of SEEDS (head
# initialisation, mini-batch order, fine-tuning order); the table gives the
# mean and the standard deviation over the seeds.
#
#   scripts/ablate.sh [OUT_DIR]          (default posereg_ablation)
#
# Settings (environment variables, defaults in brackets; the defaults are
# the demo's):
#   POSEREG [build/posereg]  MODEL [data/models/vggm_small.h5]
#   SEEDS ["1 2 3"]  CLASSES [all]  HIDDEN [256,64]
#   REPRESENTATION [bin_delta24]  the baseline's (fit --representation)
#   REAL_IMAGES [480]     per class, real-like poses (imagenet_train)
#   RENDERED_IMAGES [80]  per class, uniform poses (synthetic_train)
#   VAL_IMAGES [80]       per class, real-like poses (imagenet_val): the
#                         validation split every fit selects on
#   FINETUNE_IMAGES [3 x REAL_IMAGES]  per class, real-like poses
#                         (finetune_train): seen by fine-tuning only
#   WEIGHT_DECAY [0.01,0.1,1]  ceres: per-category candidates, chosen on validation
#   TEST_POSES [../shared/data/pascal3d/voc12val_easy_poses.csv if present]
#   TEST_IMAGES [60]      per class when there is no pose list
#   BACKGROUNDS [auto]    render --backgrounds: the photo packages'
#                         (procedural clutter when they are absent)
#   FINETUNE_EPOCHS [3]
# Every step is skipped when its output exists: rerun to resume. The rows go
# to OUT_DIR/runs.csv and the table to OUT_DIR/ablation.md
# (tools/ablation_table.py).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="${1:-posereg_ablation}"
POSEREG="${POSEREG:-$ROOT/build/posereg}"
MODEL="${MODEL:-$ROOT/data/models/vggm_small.h5}"
SEEDS="${SEEDS:-1 2 3}"
CLASSES="${CLASSES:-all}"
HIDDEN="${HIDDEN:-256,64}"
REPRESENTATION="${REPRESENTATION:-bin_delta24}"
REAL_IMAGES="${REAL_IMAGES:-480}"
RENDERED_IMAGES="${RENDERED_IMAGES:-80}"
VAL_IMAGES="${VAL_IMAGES:-80}"
WEIGHT_DECAY="${WEIGHT_DECAY:-0.01,0.1,1}"
TEST_IMAGES="${TEST_IMAGES:-60}"
FINETUNE_IMAGES="${FINETUNE_IMAGES:-$((3 * REAL_IMAGES))}"
FINETUNE_EPOCHS="${FINETUNE_EPOCHS:-3}"
BACKGROUNDS="${BACKGROUNDS:-auto}"
DEFAULT_POSES="$ROOT/../shared/data/pascal3d/voc12val_easy_poses.csv"
TEST_POSES="${TEST_POSES-$([ -f "$DEFAULT_POSES" ] && echo "$DEFAULT_POSES")}"

for tool in "$POSEREG" "$MODEL"; do
  [ -e "$tool" ] || { echo "ablate.sh: $tool not found (run scripts/build.sh)" >&2; exit 1; }
done
mkdir -p "$OUT"
DATA="$OUT/data"
RUNS="$OUT/runs.csv"
START=$(date +%s)
log() { echo "[ablate $(( $(date +%s) - START )) s] $*"; }

# ---- data: the demo's sets (same samplers, sizes and seeds).
render() {  # name args...
  local name="$1"; shift
  [ -f "$OUT/.rendered_$name" ] && return
  log "render $name"
  "$POSEREG" render --out="$DATA" --classes="$CLASSES" --size=128 \
    --backgrounds="$BACKGROUNDS" --quiet "$@"
  touch "$OUT/.rendered_$name"
}
render real --images_per_class="$REAL_IMAGES" --sampler=real --split=train \
  --source=imagenet --seed=1
render rendered --images_per_class="$RENDERED_IMAGES" --sampler=uniform \
  --split=train --source=synthetic --seed=2
render val --images_per_class="$VAL_IMAGES" --sampler=real --split=val \
  --source=imagenet --seed=4
render finetune --images_per_class="$FINETUNE_IMAGES" --sampler=real \
  --split=train --source=finetune --seed=5
if [ -n "$TEST_POSES" ]; then
  render test --pose_list="$TEST_POSES" --split=val --source=pascal --seed=3
else
  render test --images_per_class="$TEST_IMAGES" --sampler=real --split=val \
    --source=pascal --seed=3
fi

# ---- feature caches (training sets with flips, as the demo's).
cache() {  # out model layer split augment filter
  local out="$OUT/$1"
  [ -f "$out" ] && return
  log "cache $1"
  "$POSEREG" cache --dataset="$DATA" --model="$2" --layer="$3" --split="$4" \
    --augment="$5" --filter="$6" --out="$out" --quiet
}
for layer in fc6 fc7 pool5; do
  cache "real_$layer.h5" "$MODEL" "$layer" imagenet_train flip viewpoint
  cache "rend_$layer.h5" "$MODEL" "$layer" synthetic_train flip viewpoint
  cache "val_$layer.h5" "$MODEL" "$layer" imagenet_val none viewpoint
  cache "test_$layer.h5" "$MODEL" "$layer" pascal_val none vk
done
cache test_fc6_flip.h5 "$MODEL" fc6 pascal_val flip vk  # for --tta=flip

# ---- fits and evaluations.
[ -f "$RUNS" ] || echo "experiment,variant,seed,results" > "$RUNS"
record() {  # experiment variant seed results_dir
  grep -q "^$1,$2,$3," "$RUNS" || echo "$1,$2,$3,$4/results.json" >> "$RUNS"
}
evaluate() {  # heads cache dir [eval flags...]
  local heads="$1" cache="$2" dir="$3"; shift 3
  [ -f "$dir/results.json" ] || "$POSEREG" eval --heads="$heads" --cache="$cache" \
    --out="$dir" --quiet "$@" > /dev/null
}
CERES_SOLVER=(--solver=ceres_lbfgs --weight_decay="$WEIGHT_DECAY"
              --stage1_iterations=50 --stage2_iterations=150 --log_every=5)
CERES=("${CERES_SOLVER[@]}" --representation="$REPRESENTATION")
fit() {  # name seed train_caches layer [fit flags...]
  local name="$1" seed="$2" caches="$3" layer="$4"; shift 4
  local dir="$OUT/runs/$name/seed$seed"
  mkdir -p "$dir"
  if [ ! -f "$dir/heads.h5" ]; then
    log "fit $name seed $seed"
    "$POSEREG" fit --cache="$caches" --val_cache="$OUT/val_$layer.h5" \
      --hidden="$HIDDEN" --seed="$seed" --out="$dir/heads.h5" --quiet "$@" \
      > "$dir/fit.log"
  fi
  evaluate "$dir/heads.h5" "$OUT/test_$layer.h5" "$dir/eval"
}
both() { echo "$OUT/real_$1.h5,$OUT/rend_$1.h5"; }
for seed in $SEEDS; do
  base="$OUT/runs/baseline/seed$seed"
  fit baseline "$seed" "$(both fc6)" fc6 "${CERES[@]}"
  for experiment in "representation,$REPRESENTATION" "feature layer,fc6" \
      "loss,MSE then geodesic" "training data,both" "fine-tuning,before" \
      "solver,Ceres L-BFGS" "test-time augmentation,none"; do
    record "${experiment%%,*}" "${experiment#*,}" "$seed" "$base/eval"
  done

  for representation in axis_angle quaternion 6d svd bin_delta24; do
    [ "$representation" = "$REPRESENTATION" ] && continue
    fit "$representation" "$seed" "$(both fc6)" fc6 "${CERES_SOLVER[@]}" \
      --representation="$representation"
    record "representation" "$representation" "$seed" \
      "$OUT/runs/$representation/seed$seed/eval"
  done
  for layer in fc7 pool5; do
    fit "$layer" "$seed" "$(both $layer)" "$layer" "${CERES[@]}"
    record "feature layer" "$layer" "$seed" "$OUT/runs/$layer/seed$seed/eval"
  done
  fit mse_only "$seed" "$(both fc6)" fc6 "${CERES[@]}" --loss=mse
  record "loss" "MSE only" "$seed" "$OUT/runs/mse_only/seed$seed/eval"
  fit geodesic_only "$seed" "$(both fc6)" fc6 "${CERES[@]}" --mse_warm_start=false \
    --stage1_iterations=0 --stage2_iterations=200
  record "loss" "geodesic only" "$seed" "$OUT/runs/geodesic_only/seed$seed/eval"
  fit real_only "$seed" "$OUT/real_fc6.h5" fc6 "${CERES[@]}"
  record "training data" "real-like only" "$seed" "$OUT/runs/real_only/seed$seed/eval"
  fit rendered_only "$seed" "$OUT/rend_fc6.h5" fc6 "${CERES[@]}"
  record "training data" "uniform only" "$seed" "$OUT/runs/rendered_only/seed$seed/eval"
  fit adam "$seed" "$(both fc6)" fc6 --solver=adam --log_every=1 \
    --representation="$REPRESENTATION"
  record "solver" "Adam" "$seed" "$OUT/runs/adam/seed$seed/eval"
  evaluate "$base/heads.h5" "$OUT/test_fc6_flip.h5" "$base/eval_tta" --tta=flip
  record "test-time augmentation" "flip" "$seed" "$base/eval_tta"

  # After fine-tuning: the baseline's network and heads trained end to end on
  # the images of both training sets and the fine-tuning set (the demo's
  # settings: Adam 3e-5, flips, the best validation epoch kept, 0 = the
  # input), then the test set re-cached.
  ft="$OUT/runs/finetuned/seed$seed"
  mkdir -p "$OUT/runs/finetuned"
  if [ ! -f "$ft/heads.h5" ]; then
    log "finetune seed $seed"
    "$POSEREG" finetune --dataset="$DATA" \
      --split=imagenet_train+synthetic_train+finetune_train \
      --model="$MODEL" --heads="$base/heads.h5" --out="$ft" \
      --finetune_epochs="$FINETUNE_EPOCHS" --finetune_optimizer=adam \
      --finetune_learning_rate=3e-5 --finetune_val_split=imagenet_val \
      --finetune_statistics_split=imagenet_train+synthetic_train \
      --seed="$seed" --quiet > "$ft.log"
  fi
  cache "runs/finetuned/seed$seed/test_fc6.h5" "$ft/model.h5" fc6 pascal_val none vk
  evaluate "$ft/heads.h5" "$ft/test_fc6.h5" "$ft/eval"
  record "fine-tuning" "after" "$seed" "$ft/eval"
done

COMMIT="$(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo unknown)"
/usr/bin/python3 "$ROOT/tools/ablation_table.py" --runs="$RUNS" --commit="$COMMIT" \
  --settings="classes $CLASSES; representation $REPRESENTATION; $REAL_IMAGES real-like + $RENDERED_IMAGES uniform training, $VAL_IMAGES validation and $FINETUNE_IMAGES fine-tuning images per class; flips; head $HIDDEN; ceres weight decay from $WEIGHT_DECAY on validation; test poses ${TEST_POSES:-real-like sampled}; backgrounds $BACKGROUNDS; model $(basename "$MODEL"); seeds $SEEDS" \
  --out="$OUT/ablation.md"
log "done: $OUT/ablation.md"
