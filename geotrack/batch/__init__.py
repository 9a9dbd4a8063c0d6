"""The one batch runner on Dask: a local cluster or a scheduler, validated checkpoints, resume."""
