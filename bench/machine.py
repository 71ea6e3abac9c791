"""The machine a benchmark ran on, printed at its start: CPU model, the matrix extensions that
decide torch's matmul speed (AVX-512, AVX-512 BF16, AMX), torch's CPU capability, the measured
fp32 and bf16 matmul peaks and the load average.

Machines of one kind differ by 4-8x in matmul throughput (AMX or not), and other processes on a
shared machine slow every timing down, so a benchmark's numbers mean something only next to
these. Every script under ``bench/`` calls :func:`print_machine` first.
"""

from __future__ import annotations

import os
import platform
import time

FLAGS = (("avx512f", "AVX-512"), ("avx512_bf16", "AVX-512 BF16"), ("amx_bf16", "AMX-BF16"))


def cpu_model_and_flags() -> tuple[str, set]:
    """(CPU model name, set of CPU flags) from /proc/cpuinfo's first CPU; (the platform's name,
    no flags) where there is no /proc/cpuinfo."""
    info = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                info.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    name = info.get("model name") or platform.processor() or platform.machine()
    return name, set(info.get("flags", "").split())


def matmul_peaks(n: int = 2048, trials: int = 3) -> dict:
    """{"fp32": GFLOP/s, "bf16": GFLOP/s} of n x n x n torch matmuls at the current thread count:
    the best of ``trials`` timed products after one warm-up (the best, because other processes
    on a shared machine only ever slow it down)."""
    import torch

    peaks = {}
    for name, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16)):
        a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
        a @ b
        best = float("inf")
        for _ in range(trials):
            t = time.perf_counter()
            a @ b
            best = min(best, time.perf_counter() - t)
        peaks[name] = 2 * n**3 / best / 1e9
    return peaks


def describe_machine(n: int = 2048, trials: int = 3) -> tuple[list[str], dict]:
    """(lines to print, matmul peaks {"fp32", "bf16"} in GFLOP/s); see the module docstring."""
    import torch

    name, flags = cpu_model_and_flags()
    ext = ", ".join(f"{label} {'yes' if flag in flags else 'no'}" for flag, label in FLAGS)
    peaks = matmul_peaks(n, trials)
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
    lines = [
        f"machine: {name}, {os.cpu_count()} cores; {ext}; torch {torch.__version__} "
        f"(CPU capability {torch.backends.cpu.get_cpu_capability()}), {torch.get_num_threads()} threads",
        f"matmul {n}^3 peak (best of {trials}): fp32 {peaks['fp32']:.0f} GFLOP/s, "
        f"bf16 {peaks['bf16']:.0f} GFLOP/s; load average (1, 5, 15 min) {load}",
    ]
    return lines, peaks


def print_machine(n: int = 2048, trials: int = 3) -> dict:
    """Print :func:`describe_machine`'s lines; -> the matmul peaks."""
    lines, peaks = describe_machine(n, trials)
    print("\n".join(lines), flush=True)
    return peaks
