"""Loop-closure proposals from place codes: cosine similarity against all sufficiently old codes.

``s_ij = C_i . C_j / (|C_i| |C_j|)`` (Section IV-A); a code of zero norm has similarity 0 with
everything. A past code is a candidate if it is at least ``exclude_recent_s`` older than the new
one (``t_new - t_past >= exclude_recent_s``) and ``s > theta``; the ``top_k`` best candidates are
proposed, best first. The unit-normalised codes are kept in a preallocated matrix that doubles
when full, so each new code costs one matrix-vector product with the past codes.
"""

from __future__ import annotations

import numpy as np

from fusion_slam.buffers import grown
from fusion_slam.frontends.errors import FrontendError
from fusion_slam.graph.backend import Proposal


class LoopProposer:
    """Incremental cosine-similarity matcher; ``add`` returns the new node's proposals."""

    def __init__(
        self, theta: float, exclude_recent_s: float, top_k: int, initial_capacity: int = 1024
    ) -> None:
        if top_k < 1:
            raise FrontendError(f"top_k must be >= 1, got {top_k}")
        if exclude_recent_s < 0:
            raise FrontendError(f"exclude_recent_s must be >= 0, got {exclude_recent_s}")
        self.theta = float(theta)
        self.exclude_recent_us = int(round(exclude_recent_s * 1e6))
        self.top_k = int(top_k)
        capacity = max(1, int(initial_capacity))
        self._codes: np.ndarray | None = None  # (capacity, d), unit rows
        self._t_us = np.zeros(capacity, dtype=np.int64)
        self._nodes = np.zeros(capacity, dtype=np.int64)
        self._n = 0

    def __len__(self) -> int:
        return self._n

    @property
    def node_ids(self) -> np.ndarray:
        """Node ids in the order they were added."""
        return self._nodes[: self._n].copy()

    @property
    def times_us(self) -> np.ndarray:
        """Code times (µs) in the order they were added."""
        return self._t_us[: self._n].copy()

    def _grow(self, dim: int) -> None:
        if self._codes is None:
            self._codes = np.zeros((self._t_us.shape[0], dim))
        self._codes = grown(self._codes, self._n + 1)
        self._t_us = grown(self._t_us, self._n + 1)
        self._nodes = grown(self._nodes, self._n + 1)

    def similarities(self, code: np.ndarray) -> np.ndarray:
        """Cosine similarity of ``code`` with every stored code (in insertion order)."""
        if self._codes is None or self._n == 0:
            return np.zeros(0)
        unit = _unit(code, self._codes.shape[1])
        return self._codes[: self._n] @ unit

    def add(
        self, node_id: int, t_us: int, code: np.ndarray, propose: bool = True, store: bool = True
    ) -> list[Proposal]:
        """Store ``code`` of ``node_id`` at ``t_us`` and return its proposals (best first);
        ``propose=False`` only stores it (for a back-end that matches views itself),
        ``store=False`` only proposes (a keyframe that re-used a place: it is mapped already)."""
        code = np.asarray(code, dtype=np.float64).ravel()
        if self._codes is not None and code.size != self._codes.shape[1]:
            raise FrontendError(f"code size {code.size} != {self._codes.shape[1]} of earlier codes")
        if self._n and int(t_us) < int(self._t_us[self._n - 1]):
            raise FrontendError("codes must be added in time order")
        proposals: list[Proposal] = []
        if self._n and propose:
            old = int(
                np.searchsorted(self._t_us[: self._n], int(t_us) - self.exclude_recent_us, "right")
            )
            if old:
                sims = self._codes[:old] @ _unit(code, code.size)
                cand = np.flatnonzero(sims > self.theta)
                if cand.size:
                    order = cand[np.argsort(-sims[cand], kind="stable")][: self.top_k]
                    proposals = [
                        Proposal(int(node_id), int(self._nodes[j]), float(sims[j])) for j in order
                    ]
        if not store:
            return proposals
        self._grow(code.size)
        self._codes[self._n] = _unit(code, code.size)
        self._t_us[self._n] = int(t_us)
        self._nodes[self._n] = int(node_id)
        self._n += 1
        return proposals

    def similarity_matrix(self, step: int = 1) -> np.ndarray:
        """Cosine similarities (float32) of every ``step``-th stored code (for plots)."""
        if self._codes is None:
            return np.zeros((0, 0), dtype=np.float32)
        codes = self._codes[: self._n : step].astype(np.float32)
        return codes @ codes.T


def _unit(code: np.ndarray, dim: int) -> np.ndarray:
    code = np.asarray(code, dtype=np.float64).ravel()
    if code.size != dim:
        raise FrontendError(f"code size {code.size} != {dim}")
    norm = float(np.linalg.norm(code))
    return code / norm if norm > 0 else np.zeros(dim)
