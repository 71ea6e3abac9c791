#!/bin/bash
# The shipped tiny_synthetic.pt: the from-scratch fixed-world weights (docs/training/) fine-tuned
# on the randomised synthetic world in two segments of one resumable run (same --out):
#   1. 6 epochs on 2400 randomised frames (600 layouts x 4), cosine over 7200 iterations;
#   2. resumed at iteration 7200 with 200 fixed-world scenes x 4 frames mixed in (3200 frames),
#      the cosine stretched to 19000 iterations (a warm restart at lr 9.2e-4).
# The run itself started segment 2 with --max-iters 16800 and lengthened it to 19000 at
# iteration 8800 (resumed from last.pt), a lr step of a few percent.
set -e
cd "$(dirname "$0")/../../.."  # the repository root
# the base: the fixed-world run of docs/training/command.sh (or its file from git history:
# git show f26ec32:maptr_ros/weights/tiny_synthetic.pt > runs/tiny_synthetic/model.pt)
[ -f runs/tiny_synthetic/model.pt ] || sh docs/training/command.sh
COMMON=(--out runs/tiny_randomised --model tiny --no-one2many --dataset synthetic
  --world randomised --train-scenes 600 --train-frames-per-scene 4 --val-scenes 100 --val-frames-per-scene 3
  --data-seed 0 --cache-root runs/cache --cache-workers 2 --seed 0 --batch-size 2 --lr 1.5e-3
  --backbone-lr-mult 1.0 --warmup-iters 200 --grad-clip 35 --threads 2 --eval-every 1
  --eval-frames 60 --ckpt-minutes 4 --log-every 20 --init runs/tiny_synthetic/model.pt
  --export runs/tiny_randomised/model.pt --no-progress)
if [ ! -f runs/tiny_randomised/model_6ep.pt ]; then
  .venv/bin/maptr-train "${COMMON[@]}" --epochs 6
  cp runs/tiny_randomised/model.pt runs/tiny_randomised/model_6ep.pt
fi
.venv/bin/maptr-train "${COMMON[@]}" --mix-fixed-scenes 200 --epochs 14 --max-iters 19000
cp runs/tiny_randomised/model.pt maptr_ros/weights/tiny_synthetic.pt
