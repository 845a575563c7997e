"""Benchmark harnesses of rigbus, kept out of the product packages.

``gateway_bench`` (with ``gateway_actors`` and ``gateway_sink``) is the gateway latency and
throughput benchmark behind ``python -m gateway bench`` and ``benchmarks/gateway_latency.py``. It
imports the gateway runtime and python-can-remote (the ``[desk]`` extra); nothing in ``gateway``,
``controller`` or ``simrig`` imports it except the ``gateway bench`` subcommand, on use.
"""
