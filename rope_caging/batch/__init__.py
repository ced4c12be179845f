"""Batch planning over object sets and bag archives on a distributed engine (Dask.distributed).

``run_batch`` plans many inputs (meshes, bags) as one task each and writes per-input results, a
summary table and an index page; ``compare_dirs`` diffs two such runs. The engine is the optional
``batch`` extra; the modules here import it only when a batch runs.
"""
from .compare import Comparison, Thresholds, compare_dirs
from .run import BatchResult, run_batch

__all__ = ["BatchResult", "Comparison", "Thresholds", "compare_dirs", "run_batch"]
