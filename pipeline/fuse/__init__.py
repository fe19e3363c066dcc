"""``armtrack fuse``: the stage, in one small module per concept.

- :mod:`.run`: :func:`fuse_file`, the stage's one path from a source to the fused file;
- :mod:`.feed`: one segment's inputs assembled from the topics' pieces;
- :mod:`.bank`: the filters (forward, or the smoother) fed a block of every segment at a time;
- :mod:`.magnetometer`: whether each segment's field is used, and why;
- :mod:`.report`: what a run tells.
"""

from armtrack.pipeline.fuse.run import (CALIBRATION_ATTACHMENT, COMPENSATION, FILTERS, GYRO_SAMPLING, fuse_file,
                                        fusion_columns, recorded_gyro_sampling)
from armtrack.pipeline.fuse.report import FuseReport

__all__ = ["CALIBRATION_ATTACHMENT", "COMPENSATION", "FILTERS", "GYRO_SAMPLING", "FuseReport", "fuse_file",
           "fusion_columns", "recorded_gyro_sampling"]
