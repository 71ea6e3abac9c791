#!/usr/bin/env bash
# The portability probe: the test suite on other arithmetic than this CPU's fastest kernels, then
# once more beside a busy core. Passes only if no test depends on the last bit of a CPU's
# arithmetic or on an idle machine.
#
#   bash scripts/portability_probe.sh [plain|busy|both] [--numpy] [pytest arguments...]
#
# plain: torch without SIMD kernels (ATEN_CPU_CAPABILITY=default), OpenCV's optimised code off
#        (cv2.setUseOptimized(False) in the test process: MAPTR_CV_OPTIMIZED=0, test/conftest.py)
#        and its SIMD dispatch off in every process (OPENCV_CPU_DISABLE);
# busy:  the same, with a busy loop on one core beside it for the whole run;
# both:  plain, then busy (the default).
# --numpy adds numpy without AVX-512 kernels (NPY_DISABLE_CPU_FEATURES) and OpenBLAS's generic
#        x86-64 kernels (OPENBLAS_CORETYPE=Prescott) for numpy's matrix products.
# The pytest arguments go to scripts/test.sh (default: the whole suite).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
MODE=both
case "${1:-}" in plain | busy | both) MODE=$1 && shift ;; esac
if [ "${1:-}" = "--numpy" ]; then
  shift
  export NPY_DISABLE_CPU_FEATURES="AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR"
  export OPENBLAS_CORETYPE=Prescott
fi
export ATEN_CPU_CAPABILITY=default
export MAPTR_CV_OPTIMIZED=0
export OPENCV_CPU_DISABLE=AVX512-SKX,AVX512-COMMON,AVX512F,AVX2,FMA3,FP16,AVX,SSE4.2,POPCNT,SSE4.1,SSSE3

run_plain() {
  echo "portability probe: plain (ATEN_CPU_CAPABILITY=$ATEN_CPU_CAPABILITY, OpenCV optimisations off)"
  bash "$ROOT/scripts/test.sh" "$@"
}

run_busy() {
  echo "portability probe: busy (the same, one core kept busy)"
  bash -c 'while :; do :; done' &
  local busy=$!
  trap "kill $busy 2>/dev/null || true" EXIT
  bash "$ROOT/scripts/test.sh" "$@"
  kill "$busy" 2>/dev/null || true
  trap - EXIT
}

case "$MODE" in
  plain) run_plain "$@" ;;
  busy) run_busy "$@" ;;
  both)
    run_plain "$@"
    run_busy "$@"
    ;;
esac
echo "portability probe: passed ($MODE)"
