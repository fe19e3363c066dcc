"""A topic's messages as flat arrays: the unit the reader yields and the writer takes.

A :class:`MessageBlock` holds n encoded messages of one channel without a Python object per
message: one byte buffer with each payload's offset and length, and the record fields
(log time, publish time, sequence). Copying a topic through a stage moves its block.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class MessageBlock:
    data: np.ndarray  # uint8, flat
    offsets: np.ndarray  # int64, start of each payload in data
    lengths: np.ndarray  # int64
    log_time: np.ndarray  # int64 ns
    publish_time: np.ndarray  # int64 ns
    sequence: np.ndarray  # uint32

    def __len__(self) -> int:
        return len(self.offsets)

    @classmethod
    def from_payloads(cls, payloads: list[bytes], log_time):
        """A block of variable-size payloads (low-rate topics such as logs)."""
        lengths = np.fromiter((len(p) for p in payloads), np.int64, len(payloads))
        offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        log_time = np.asarray(log_time, np.int64)
        return cls(
            data=np.frombuffer(b"".join(payloads), np.uint8).copy(),
            offsets=offsets,
            lengths=lengths,
            log_time=log_time,
            publish_time=log_time,
            sequence=np.arange(len(payloads), dtype=np.uint32),
        )

    @classmethod
    def concatenate(cls, parts: list["MessageBlock"]) -> "MessageBlock":
        if len(parts) == 1:
            return parts[0]
        if not parts:
            return cls.empty()
        sizes = np.array([p.data.size for p in parts], np.int64)
        shifts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        return cls(
            data=np.concatenate([p.data for p in parts]),
            offsets=np.concatenate([p.offsets + s for p, s in zip(parts, shifts)]),
            lengths=np.concatenate([p.lengths for p in parts]),
            log_time=np.concatenate([p.log_time for p in parts]),
            publish_time=np.concatenate([p.publish_time for p in parts]),
            sequence=np.concatenate([p.sequence for p in parts]),
        )

    @classmethod
    def empty(cls) -> "MessageBlock":
        z = np.zeros(0, np.int64)
        return cls(np.zeros(0, np.uint8), z, z, z, z, np.zeros(0, np.uint32))

    def payload(self, i: int) -> bytes:
        o = int(self.offsets[i])
        return self.data[o : o + int(self.lengths[i])].tobytes()
