"""Struct2Hair job workers: claim jobs from the database queue and run the pipeline."""

from .runner import Worker, run_worker

__all__ = ["Worker", "run_worker"]
