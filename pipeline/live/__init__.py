"""The live view: a capture or a recording served over the Foxglove WebSocket protocol while it
runs (:mod:`.server`), the topics encoded as the files hold them (:mod:`.encode`), the arm fused
a block at a time (:mod:`.arm`) on a thread of its own behind a bounded queue (:mod:`.view`),
from a capture's frames (:mod:`.frames`, :mod:`.capture`) or a file replayed (:mod:`.replay`)."""
