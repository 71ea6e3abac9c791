#!/bin/sh
# The fixed-world base of the default weights (fine-tuned after: randomised/command.sh) (re-running this resumes from runs/tiny_synthetic/last.pt).
cd "$(dirname "$0")/../.." && exec .venv/bin/maptr-train --out runs/tiny_synthetic --model tiny --no-one2many \
  --dataset synthetic --train-scenes 300 --train-frames-per-scene 8 --val-scenes 100 --val-frames-per-scene 3 \
  --data-seed 0 --cache-root runs/cache --seed 0 \
  --epochs 14 --batch-size 2 --lr 2e-3 --backbone-lr-mult 1.0 --warmup-iters 300 --grad-clip 35 \
  --threads 2 --eval-every 1 --eval-frames 60 --ckpt-minutes 4 --log-every 20 \
  --export runs/tiny_synthetic/model.pt "$@"
