"""One decoded topic: whole columns of arrays, and its strings."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class TopicData:
    """One decoded topic: columns by name (see :meth:`Layout.decode`) and its strings.

    ``t`` is the header stamp (int64 ns) where the type has one; ``log_time`` is the MCAP
    record's log time. ``strings`` holds ``frame_id`` and other string fields: one value when
    every message agrees, else an array with one value per message.
    """

    topic: str
    type_name: str
    log_time: np.ndarray
    columns: dict[str, np.ndarray]
    strings: dict[str, object]

    def __len__(self) -> int:
        return len(self.log_time)

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"] if "t" in self.columns else self.log_time

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"topic {self.topic} ({self.type_name}) has no column {name!r}; "
                           f"it has {sorted(self.columns)}") from None

    def scalar_columns(self) -> dict[str, np.ndarray]:
        """One column per scalar field, the header stamp left out: vectors as ``.x .y .z``,
        quaternions ``.w .x .y .z``, others ``[i]``; views (a constant field's have stride 0)."""
        flat: dict[str, np.ndarray] = {}
        for name, col in self.columns.items():
            if name == "t":
                continue
            if col.ndim == 1:
                flat[name] = col
                continue
            for i, label in enumerate(_component_labels(name, col.shape[1])):
                flat[label] = col[:, i]
        return flat

    def to_dataframe(self):
        """A pandas DataFrame indexed by time (the header stamp), one column per scalar."""
        import pandas as pd

        index = pd.DatetimeIndex(self.t.astype("datetime64[ns]"), name="time")
        return pd.DataFrame({"log_time_ns": self.log_time, **self.scalar_columns()}, index=index)


def _component_labels(name: str, k: int) -> list[str]:
    if k == 3:
        return [f"{name}.{c}" for c in "xyz"]
    if k == 4:
        return [f"{name}.{c}" for c in "wxyz"]
    return [f"{name}[{i}]" for i in range(k)]
