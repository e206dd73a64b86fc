"""Loop-closure proposals from place codes: cosine similarity against all sufficiently old codes.

``s_ij = C_i . C_j / (|C_i| |C_j|)`` (Section IV-A); a code of zero norm has similarity 0 with
everything. A past code is a candidate if it is at least ``exclude_recent_s`` older than the new
one (``t_new - t_past >= exclude_recent_s``) and ``s > theta``; the ``top_k`` best candidates are
proposed, best first. The unit-normalised codes are kept in a preallocated matrix that doubles
when full, so each new code costs one matrix-vector product with the past codes.

**Sequence matching** (ours, off by default: ``sequence_length=1`` is the paper's single-code
matching). In aliased places (aisles built from a few rack designs) one code matches many places; a
run of codes matches far fewer. With ``sequence_length = L > 1`` the score of past code ``j`` for
the new query ``i`` is the mean similarity along a line through the similarity matrix, as in
SeqSLAM (Milford and Wyeth 2012): ``mean_l s(i - l, j - round(l v))`` for ``l = 0 .. L-1``,
maximised over the slopes ``v`` in ``sequence_slopes`` (relative speeds of the two passes).
``i - l`` counts the queries given to :meth:`LoopProposer.add`, ``j - round(l v)`` the stored
codes; terms that fall before the first stored code, or on a code stored after query ``i - l``,
are left out of the mean, and a candidate needs at least ``ceil(L / 2)`` terms. ``theta`` then
thresholds that mean. The proposer keeps the similarity rows of the last ``L - 1`` queries
(``L - 1`` floats per stored code), so the cost per new code stays one matrix-vector product plus
``L * len(sequence_slopes)`` vector additions.

**Re-encoding** (ours, ``frontend.reencode_drift > 0``): :class:`ReencodingProposer` keeps each
stored place's input window (``frontends.frontend.CodeWindow``: the input spikes of the last
``reencode_span_s``, a fixed span, so a place's memory does not grow with the flight) next to its
code. Query and stored codes are the windows encoded from rest with learning off by the current
dictionaries and scaled by the current on-line window scaler (the front-end's ``encode_windows``), so a
place and its revisit are coded by the same function. Before each new code the proposer measures
how far the dictionaries have moved since the stored codes were last encoded,
``sqrt(sum ||A - A_ref||_F^2 / sum ||A_ref||_F^2)`` over every ensemble's Phi and W (the largest
ensemble's figure counts), and once it exceeds ``reencode_drift`` it encodes every stored window
again in one batch (``kernels._encode_windows``) and replaces the stored codes.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from typing import Protocol

import numpy as np

from fusion_slam.buffers import grown
from fusion_slam.frontends.errors import FrontendError
from fusion_slam.types import Proposal

log = logging.getLogger(__name__)


class LoopProposer:
    """Incremental cosine-similarity matcher; ``add`` returns the new node's proposals."""

    def __init__(
        self,
        theta: float,
        exclude_recent_s: float,
        top_k: int,
        initial_capacity: int = 1024,
        sequence_length: int = 1,
        sequence_slopes: tuple[float, ...] = (1.0,),
    ) -> None:
        if top_k < 1:
            raise FrontendError(f"top_k must be >= 1, got {top_k}")
        if exclude_recent_s < 0:
            raise FrontendError(f"exclude_recent_s must be >= 0, got {exclude_recent_s}")
        if sequence_length < 1:
            raise FrontendError(f"sequence_length must be >= 1, got {sequence_length}")
        if len(sequence_slopes) == 0 or not all(v > 0 for v in sequence_slopes):
            raise FrontendError(f"sequence_slopes must be positive, got {sequence_slopes}")
        self.sequence_length = int(sequence_length)
        self.sequence_slopes = tuple(float(v) for v in sequence_slopes)
        # similarity rows of the last L - 1 queries, newest last (sequence matching)
        self._history: deque[np.ndarray] = deque(maxlen=self.sequence_length - 1)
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
        unit = self._prepare(np.asarray(code, dtype=np.float64).ravel(), self._codes.shape[1])
        return self._scores(self._codes[: self._n], unit)

    # -- the similarity (subclasses replace both: fusion_slam.frontends.sad) --------------------
    def _prepare(self, code: np.ndarray, dim: int) -> np.ndarray:
        """The stored form of ``code``: the unit vector."""
        return _unit(code, dim)

    def _scores(self, rows: np.ndarray, prepared: np.ndarray) -> np.ndarray:
        """Similarities of stored ``rows`` with one prepared code: the cosine."""
        return rows @ prepared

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
        unit = self._prepare(code, code.size)
        proposals: list[Proposal] = []
        sims = None
        if self.sequence_length > 1:  # every query's row is needed by the next L - 1 queries
            sims = self._scores(self._codes[: self._n], unit) if self._n else np.zeros(0)
        if self._n and propose:
            old = int(
                np.searchsorted(self._t_us[: self._n], int(t_us) - self.exclude_recent_us, "right")
            )
            if old:
                if sims is None:
                    scores = self._scores(self._codes[:old], unit)
                else:
                    scores = self._sequence_scores(sims, old)
                cand = np.flatnonzero(scores > self.theta)
                if cand.size:
                    order = cand[np.argsort(-scores[cand], kind="stable")][: self.top_k]
                    proposals = [
                        Proposal(int(node_id), int(self._nodes[j]), float(scores[j])) for j in order
                    ]
        if sims is not None:
            self._history.append(sims)
        if not store:
            return proposals
        self._grow(code.size)
        self._codes[self._n] = unit
        self._t_us[self._n] = int(t_us)
        self._nodes[self._n] = int(node_id)
        self._n += 1
        return proposals

    def _sequence_scores(self, sims: np.ndarray, old: int) -> np.ndarray:
        """Sequence score (see the module docstring) of stored codes ``0 .. old-1`` for the
        query whose similarities with the stored codes are ``sims``; -inf where too few terms."""
        rows = [sims, *reversed(self._history)]  # rows[l]: the query l steps back
        need = (self.sequence_length + 1) // 2
        best = np.full(old, -np.inf)
        for slope in self.sequence_slopes:
            total = np.zeros(old)
            count = np.zeros(old, dtype=np.int64)
            for lag, row in enumerate(rows):
                shift = int(round(lag * slope))  # candidate j pairs with stored code j - shift
                end = min(old, row.size + shift)
                if end > shift:
                    total[shift:end] += row[: end - shift]
                    count[shift:end] += 1
            mean = np.where(count >= need, total / np.maximum(count, 1), -np.inf)
            np.maximum(best, mean, out=best)
        return best

    def similarity_matrix(self, step: int = 1) -> np.ndarray:
        """Cosine similarities (float32) of every ``step``-th stored code (for plots)."""
        if self._codes is None:
            return np.zeros((0, 0), dtype=np.float32)
        codes = self._codes[: self._n : step].astype(np.float32)
        return codes @ codes.T


class WindowEncoder(Protocol):
    """What :class:`ReencodingProposer` needs of a front-end (``SnnFrontend``)."""

    names: tuple[str, ...]

    def encode_windows(self, windows: list) -> np.ndarray: ...

    def dictionary_state(self) -> list[np.ndarray]: ...


class ReencodingProposer(LoopProposer):
    """:class:`LoopProposer` over codes that ``encoder`` computes from stored input windows
    with its current dictionaries, encoded again when they have moved by more than
    ``reencode_drift`` (see the module docstring)."""

    def __init__(
        self,
        *,
        encoder: WindowEncoder,
        reencode_drift: float,
        theta: float,
        exclude_recent_s: float,
        top_k: int,
        sequence_length: int,
        sequence_slopes: tuple[float, ...],
    ) -> None:
        if not reencode_drift > 0:
            raise FrontendError(f"reencode_drift must be > 0, got {reencode_drift}")
        super().__init__(
            theta=theta,
            exclude_recent_s=exclude_recent_s,
            top_k=top_k,
            sequence_length=sequence_length,
            sequence_slopes=sequence_slopes,
        )
        self.encoder = encoder
        self.reencode_drift = float(reencode_drift)
        self._windows: list = []
        self._reference: list[np.ndarray] | None = None
        self.last_code: np.ndarray | None = None  # the last query's code
        self.drift = 0.0  # the dictionaries' drift at the last query
        self.n_reencodes = 0
        self.reencode_s = 0.0  # wall time (s) of all re-encodings
        self.reencoded_codes = 0  # stored codes encoded again, summed over re-encodings

    @property
    def window_bytes(self) -> int:
        """Bytes of the stored input windows (the memory re-encoding adds)."""
        return sum(w.nbytes for w in self._windows)

    def dictionary_drift(self) -> float:
        """Relative Frobenius drift of the dictionaries since the stored codes were encoded
        (the largest of the ensembles'; 0 before the first code)."""
        if self._reference is None:
            return 0.0
        state = self.encoder.dictionary_state()
        worst = 0.0
        for k in range(0, len(state), 2):  # [Phi, W] per ensemble
            num = sum(
                float(np.sum((a - r) ** 2))
                for a, r in zip(state[k : k + 2], self._reference[k : k + 2])
            )
            den = sum(float(np.sum(r**2)) for r in self._reference[k : k + 2])
            worst = max(worst, (num / den) ** 0.5 if den > 0 else 0.0)
        return worst

    def reencode(self) -> None:
        """Encode every stored window with the current dictionaries and scaler; replace the
        stored codes and take the dictionaries as the new reference."""
        started = time.perf_counter()
        if self._n:
            codes = self.encoder.encode_windows(self._windows)
            dim = self._codes.shape[1]
            for j, code in enumerate(codes):
                self._codes[j] = self._prepare(code, dim)
            self.n_reencodes += 1
            self.reencoded_codes += self._n
        self._reference = self.encoder.dictionary_state()
        spent = time.perf_counter() - started
        self.reencode_s += spent
        if self._n:
            log.debug(
                "re-encoded %d stored places in %.1f ms (drift %.4f)",
                self._n,
                1e3 * spent,
                self.drift,
            )

    def add(
        self,
        node_id: int,
        t_us: int,
        code: np.ndarray,
        propose: bool = True,
        store: bool = True,
        window=None,
    ) -> list[Proposal]:
        """:meth:`LoopProposer.add` with the code of ``window`` (the ``CodeWindow`` of the
        front-end's ``code``, which is not used); re-encodes the stored codes first if the
        dictionaries have moved more than ``reencode_drift``."""
        if window is None:
            raise FrontendError(
                "the re-encoding proposer needs each code's input window "
                "(a front-end built with frontend.reencode_drift > 0)"
            )
        self.drift = self.dictionary_drift()
        if self._reference is None or self.drift > self.reencode_drift:
            self.reencode()
        self.last_code = self.encoder.encode_windows([window])[0]
        proposals = super().add(node_id, t_us, self.last_code, propose, store)
        if store:
            self._windows.append(window)
        return proposals


def _unit(code: np.ndarray, dim: int) -> np.ndarray:
    code = np.asarray(code, dtype=np.float64).ravel()
    if code.size != dim:
        raise FrontendError(f"code size {code.size} != {dim}")
    norm = float(np.linalg.norm(code))
    return code / norm if norm > 0 else np.zeros(dim)
