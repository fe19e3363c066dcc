"""Batches: many inputs through one stage, on this machine or a Dask cluster.

- :mod:`.run`: the batch (inputs expanded, outputs named, the summary);
- :mod:`.stages`: each stage as one call on local paths;
- :mod:`.engines`: where the tasks run (processes here, or a cluster).
"""
