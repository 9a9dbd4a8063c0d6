"""The paired closed-loop evaluation on Dask: every strategy flies the same target tracks; CIs."""
