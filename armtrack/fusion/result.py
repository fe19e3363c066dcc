"""What the filter gives per sample (:class:`FusionResult`), and joining the results of blocks."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass
class FusionResult:
    q: np.ndarray  # (n, 4) q_W<-S, scalar first
    bias: np.ndarray  # (n, 3) rad/s
    epsilon: np.ndarray  # (n,) m/s^2: |a| - g of the observation used
    innovation: np.ndarray  # (n, 3): tilt (2) and heading (rad) residuals, NaN where unused
    nis: np.ndarray  # (n,)
    flags: np.ndarray  # (n,) uint8, see kernel.FLAG_*
    attitude_var: np.ndarray  # (n, 3) rad^2, diagonal of the forward filter's attitude error covariance

    def __len__(self) -> int:
        return len(self.q)

    def rows(self, a: int, b: int) -> "FusionResult":
        """Samples a..b-1."""
        return FusionResult(self.q[a:b], self.bias[a:b], self.epsilon[a:b], self.innovation[a:b], self.nis[a:b],
                            self.flags[a:b], self.attitude_var[a:b])

    @classmethod
    def empty(cls, n: int) -> "FusionResult":
        """Room for n samples (the kernel writes into it)."""
        return cls(np.empty((n, 4)), np.empty((n, 3)), np.empty(n), np.empty((n, 3)), np.empty(n),
                   np.empty(n, np.uint8), np.empty((n, 3)))


def concatenate_results(parts: list[FusionResult]) -> FusionResult:
    """FusionResults of consecutive blocks as one."""
    if len(parts) == 1:
        return parts[0]
    if not parts:
        return FusionResult.empty(0)
    return FusionResult(*(np.concatenate([getattr(p, name) for p in parts]) for name in _NAMES))


#: the fields' names, looked up once (dataclasses.fields is dear at a live view's every push)
_NAMES = tuple(f.name for f in fields(FusionResult))
