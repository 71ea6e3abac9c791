"""Matrix-product peaks of the inference runtimes on this machine, measured as the benchmarks
measure torch's (``machine.matmul_peaks``): large square products, the best of several trials.

``openvino_peaks(n, trials)``: OpenVINO's CPU plugin on one n x n x n MatMul (a constant right
side, as the network's weights are): ``fp32`` (f32 hint), ``bf16`` (bf16 hint; CPUs with
AVX512-BF16 or AMX) and ``int8`` (the product quantised by NNCF, run by OpenVINO's int8 kernels:
VNNI or AMX). A route can then be held against the fastest of torch's and the engine's own peak,
so that no route shows more than 100 % of a peak.
"""

from __future__ import annotations

import time

import numpy as np


def _best(request, feed, trials: int) -> float:
    request.infer(feed)
    best = float("inf")
    for _ in range(trials):
        t = time.perf_counter()
        request.infer(feed)
        best = min(best, time.perf_counter() - t)
    return best


def openvino_peaks(n: int = 2048, trials: int = 5, threads: int | None = None) -> dict:
    """{"fp32", "bf16", "int8": GFLOP/s} of OpenVINO on n^3 matmuls (keys missing where this CPU or
    this install cannot run that precision: no bf16 support, no nncf)."""
    import openvino as ov
    from openvino import opset13 as ops

    core = ov.Core()
    rng = np.random.default_rng(0)
    a = rng.standard_normal((n, n)).astype(np.float32)
    b = rng.standard_normal((n, n)).astype(np.float32)
    param = ops.parameter([n, n], ov.Type.f32, name="a")
    model = ov.Model([ops.matmul(param, ops.constant(b), False, False)], [param], "matmul")
    config = {"PERFORMANCE_HINT": "LATENCY"}
    if threads:
        config["INFERENCE_NUM_THREADS"] = threads
    caps = core.get_property("CPU", "OPTIMIZATION_CAPABILITIES")
    peaks = {}
    for name, hint in (("fp32", "f32"), ("bf16", "bf16")):
        if hint == "bf16" and "BF16" not in caps:
            continue
        compiled = core.compile_model(model, "CPU", {**config, "INFERENCE_PRECISION_HINT": hint})
        peaks[name] = 2 * n**3 / _best(compiled.create_infer_request(), {"a": a}, trials) / 1e9
    try:
        import logging

        import nncf
    except ImportError:
        return peaks
    nncf.set_log_level(logging.ERROR)
    quantized = nncf.quantize(model, nncf.Dataset([{"a": a}]), subset_size=1, fast_bias_correction=True)
    compiled = core.compile_model(quantized, "CPU", {**config, "INFERENCE_PRECISION_HINT": "f32"})
    peaks["int8"] = 2 * n**3 / _best(compiled.create_infer_request(), {"a": a}, trials) / 1e9
    return peaks


if __name__ == "__main__":
    print(openvino_peaks())
