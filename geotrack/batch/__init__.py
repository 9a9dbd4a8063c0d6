"""Batch work on Dask: the local cluster or a scheduler, checkpointed parts, resume."""
