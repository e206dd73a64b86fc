"""Which loop-closure proposals of the ``gtsam`` back-end are verified, and the log of verdicts.

:class:`ClosureGate` holds the decisions around the geometric verification
(``fusion_slam.graph.loop_verify``), not the verification itself: a proposal is skipped when
its pair of places is closed already, its query closed in this round, a closure a few keyframes
ago still holds (``loop.spacing_nodes``), or (for a keyframe that re-used a place) it points into
a region the place is tied to already; the correction gate follows the pose uncertainty
(``loop.gate_sigmas`` x the relative position sigma, at least ``loop.min_gate_m``); a heading
factor needs the same spacing. Every verdict is logged as a
:class:`~fusion_slam.graph.backend.ClosureDecision`.
"""

from __future__ import annotations

import numpy as np

from fusion_slam.buffers import HandOffLog
from fusion_slam.graph.loop_verify import VerificationResult
from fusion_slam.types import ClosureDecision, Proposal

_LONG_AGO = -(10**9)  # "no closure yet" as a keyframe id


class ClosureGate:
    """Proposal gating, the places each place is tied to, and the verdict log.

    ``submap_radius_nodes``: a re-used place's own submap reaches this far; ``spacing_nodes``:
    keyframes after a closure (or heading factor) during which no other is tried;
    ``gate_sigmas`` / ``min_gate_m``: the correction gate."""

    def __init__(
        self, *, submap_radius_nodes: int, spacing_nodes: int, gate_sigmas: float, min_gate_m: float
    ):
        self.submap_radius_nodes = int(submap_radius_nodes)
        self.spacing_nodes = int(spacing_nodes)
        self.gate_sigmas = float(gate_sigmas)
        self.min_gate_m = float(min_gate_m)
        self._last_closed_keyframe = _LONG_AGO  # the last keyframe whose place got a loop factor
        self._last_heading_keyframe = _LONG_AGO  # ... and a heading factor
        self._closed: set[tuple[int, int]] = set()  # (query, match) places with a loop factor
        self.ties: dict[int, list[int]] = {}  # place -> places it has loop / heading factors to
        self._log: HandOffLog[ClosureDecision] = HandOffLog()
        self.n_heading = 0  # heading_only verdicts

    def skip_reason(
        self, keyframe: int, query: int, match: int, closed_now: set[int], reused: bool
    ) -> str | None:
        """Why the proposal of ``keyframe`` (place ``query``; ``reused``: the keyframe re-used
        that place) for place ``match`` is not verified; None when it should be."""
        radius = self.submap_radius_nodes
        if reused:  # a re-used place: only a region it is not tied to
            if abs(query - match) <= radius:  # its own place's submap
                return "re-used place"
            if any(abs(t - match) <= radius for t in self.ties.get(query, ())):
                return "re-used place already tied there"
        if (query, match) in self._closed:
            return "duplicate"
        if query in closed_now:  # one verified closure per node is enough
            return "node already closed"
        since = keyframe - self._last_closed_keyframe
        if 0 < since < self.spacing_nodes:  # a closure a moment ago holds
            return f"closed {since} nodes ago"
        return None

    def correction_gate_m(self, position_variance_m2: float) -> float:
        """How far verification may move the query relative to the match: ``gate_sigmas`` x the
        relative position sigma (``position_variance_m2``: both places' marginal position
        variances summed -- conservative, correlations ignored), at least ``min_gate_m``."""
        return max(self.min_gate_m, self.gate_sigmas * float(np.sqrt(position_variance_m2)))

    def heading_allowed(self, keyframe: int, result: VerificationResult) -> bool:
        """True when ``result`` may enter as a heading factor (the spacing also keeps a node to
        one heading factor)."""
        return result.heading_only and keyframe - self._last_heading_keyframe >= self.spacing_nodes

    def closed(self, query: int, match: int, keyframe: int | None = None) -> None:
        """Places ``query`` -> ``match`` got a loop factor (from ``keyframe``'s proposal, which
        starts the spacing; None: a closure outside the proposals)."""
        self._closed.add((query, match))
        if keyframe is not None:
            self._last_closed_keyframe = keyframe

    def headed(self, keyframe: int) -> None:
        """``keyframe``'s proposal entered as a heading factor (starts the heading spacing)."""
        self._last_heading_keyframe = keyframe

    def tie(self, query: int, match: int) -> None:
        """Place ``query`` has a loop or heading factor to place ``match``."""
        self.ties.setdefault(query, []).append(match)

    def decide(
        self,
        proposal: Proposal,
        result: VerificationResult,
        query_t_us: int,
        match_t_us: int,
        heading_used: bool = False,
        sigma_yaw_rad: float = float("nan"),
    ) -> None:
        """Log the verdict ``result`` on ``proposal`` (keyframes stamped ``query_t_us`` /
        ``match_t_us``; ``sigma_yaw_rad``: the pair's relative heading sigma it was judged
        with)."""
        rel = result.relative_xyyaw
        across_m, along_m, ridge_yaw = result.axes()
        self._log.append(
            ClosureDecision(
                query=int(proposal.query),
                match=int(proposal.match),
                query_t_us=int(query_t_us),
                match_t_us=int(match_t_us),
                score=float(proposal.score),
                accepted=bool(result.accepted),
                reason=result.reason,
                fitness=result.fitness,
                rmse_m=result.rmse_m,
                dx_m=float(rel[0]),
                dy_m=float(rel[1]),
                dyaw_rad=float(rel[2]),
                correction_m=result.correction_m,
                ambiguity=result.ambiguity,
                heading_only=heading_used,
                ridge=heading_used and result.ridge,
                sigma_across_m=across_m,
                sigma_along_m=along_m,
                ridge_yaw_rad=ridge_yaw,
                sigma_yaw_rad=float(sigma_yaw_rad),
                yaw_spread_rad=result.yaw_spread_rad,
            )
        )
        self.n_heading += bool(heading_used)

    def log(self, start: int = 0) -> list[ClosureDecision]:
        """Every verdict so far, from the ``start``-th on."""
        return self._log.since(start)

    def forget(self, before: int) -> None:
        """Drop the verdicts before the ``before``-th (handed off); the count goes on."""
        self._log.forget(before)


__all__ = ["ClosureGate"]
