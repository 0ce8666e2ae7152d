"""Benchmarks of the zenswarm engine (run with OPENBLAS_NUM_THREADS=1; see benchmarks/README.md)."""
