#!/bin/bash
# fine-tune the shipped tiny weights on the randomised synthetic world (resumable)
cd "$(dirname "$0")/../../.."  # the repository root
exec .venv/bin/maptr-train --out runs/tiny_randomised --model tiny --no-one2many --dataset synthetic \
  --world randomised --train-scenes 600 --train-frames-per-scene 4 --val-scenes 100 --val-frames-per-scene 3 \
  --data-seed 0 --cache-root runs/cache --cache-workers 2 --seed 0 --epochs 6 --batch-size 2 --lr 1.5e-3 \
  --backbone-lr-mult 1.0 --warmup-iters 200 --grad-clip 35 --threads 2 --eval-every 1 \
  --eval-frames 60 --ckpt-minutes 4 --log-every 20 --init maptr_ros/weights/tiny_synthetic.pt \
  --export runs/tiny_randomised/model.pt --no-progress
