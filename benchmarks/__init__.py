"""Throughput benchmarks of the auvjax engine (a harness, not tests).

``python -m benchmarks.throughput --json out.json`` measures the engine and its baselines;
``python -m benchmarks.scaling`` measures the cost against the fleet size;
``python -m benchmarks.ci`` is the short regression check run by ``.ci/run``;
``benchmarks/gpu.sh`` runs the harness on one NVIDIA GPU. Results go to ``benchmarks/results/``.
"""
