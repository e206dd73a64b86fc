"""Pairwise consistency of heading measurements (PCM, Mangelson et al. 2018, for yaw only).

A heading factor (a registration whose place was rejected but whose rotation is kept, see
``fusion_slam.graph.pose_graph``) measures ``z = yaw_q - yaw_m``, the query place's heading
relative to the match's. Two of them, ``i`` and ``j``, close a cycle with the odometry between the
two queries and between the two matches; with dead-reckoned headings ``psi`` the cycle's yaw error
is

    r_ij = wrap((z_i - z_j) - ((psi_qi - psi_qj) - (psi_mi - psi_mj)))        (PCM eq. 7, yaw)

which does not depend on the graph's estimate. The odometry's heading error is the gyro bias
times the time flown plus the odometry's own yaw noise, so with a bias sigma ``sigma_b`` and
``V(t)`` the odometry's accumulated yaw variance the cycle's variance is

    var_ij = 2 sigma_z^2 + (sigma_b * ((t_qi - t_qj) - (t_mi - t_mj)))^2
             + |V(t_qi) - V(t_qj)| + |V(t_mi) - V(t_mj)|

(a revisit flown at the speed of the first pass cancels the bias). The pair is *consistent* when
``r_ij^2 <= chi2_1(quantile) * var_ij``. A pair says something only when its cycle is no less
precise than the two measurements themselves (odometry part of ``var_ij`` at most
``2 sigma_z^2``;
otherwise any two headings agree) and when the two registrations share no scan (query places
and match places more than two submap radii apart: consecutive registrations see the same
points, so their errors are one error). Only such *informative* consistent pairs are edges of the
consistency graph.

A candidate enters the graph once it belongs to a clique of at least ``min_support + 1``
mutually consistent candidates (the maximum clique of its closed neighbourhood, ``networkx``);
every member of that clique enters with it. Each new candidate re-tests itself and the waiting
candidates it is consistent with. Verified loop closures join the pool as members that are
in the graph already: they support heading candidates, and are never held back. The pool keeps
the newest ``max_pool`` candidates (a bound on work, not a claim about the world); one that
leaves the pool unsupported never enters.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import networkx as nx
from scipy.stats import chi2

from fusion_slam.types import wrap_angle


@dataclass
class HeadingCandidate:
    """One heading measurement: query keyframe / place, match place, their times (s),
    dead-reckoned headings (rad) and accumulated odometry yaw variances (rad^2), the measured
    relative heading ``dyaw_rad`` (query minus match) and the gyro bias sigma (rad/s) at the
    query. ``payload`` is the caller's (what it needs to add the factor and log the verdict once
    the candidate enters); ``support`` counts its consistent partners so far."""

    query_keyframe: int
    query_place: int
    match_place: int
    query_t_s: float
    match_t_s: float
    query_yaw_rad: float
    match_yaw_rad: float
    query_yaw_var_rad2: float
    match_yaw_var_rad2: float
    dyaw_rad: float
    bias_sigma_rad_s: float
    payload: Any = None
    entered: bool = False
    support: int = 0


class HeadingConsistency:
    """Holds heading candidates back until consistent ones support them.

    ``sigma_rad``: a heading measurement's sigma (the factor's); ``quantile``: chi-square (1 dof)
    probability of the consistency test; ``min_support``: consistent partners a candidate needs
    (0: every candidate enters at once, the check is off); ``independent_places``: query and match
    places of two partners must be further apart than this (two submap radii);
    ``max_pool``: candidates kept for pairing."""

    def __init__(
        self,
        *,
        sigma_rad: float,
        quantile: float,
        min_support: int,
        independent_places: int,
        max_pool: int,
    ) -> None:
        self.sigma_rad = float(sigma_rad)
        self.min_support = int(min_support)
        self.independent_places = int(independent_places)
        self.max_pool = int(max_pool)
        self._chi2 = float(chi2.ppf(quantile, 1))
        self._graph = nx.Graph()
        self._pool: dict[int, HeadingCandidate] = {}
        self._next_id = 0
        self._expired: list[HeadingCandidate] = []

    @property
    def enabled(self) -> bool:
        """False when every candidate enters at once (``min_support`` 0)."""
        return self.min_support > 0

    def consistent(self, a: HeadingCandidate, b: HeadingCandidate) -> bool:
        """True when ``a`` and ``b`` are an informative, consistent pair (module docstring)."""
        sep = self.independent_places
        if abs(a.query_place - b.query_place) <= sep or abs(a.match_place - b.match_place) <= sep:
            return False
        sigma_b = max(a.bias_sigma_rad_s, b.bias_sigma_rad_s)
        gap_s = (a.query_t_s - b.query_t_s) - (a.match_t_s - b.match_t_s)
        var_meas = 2.0 * self.sigma_rad**2
        var_drift = (sigma_b * gap_s) ** 2
        var_drift += abs(a.query_yaw_var_rad2 - b.query_yaw_var_rad2)
        var_drift += abs(a.match_yaw_var_rad2 - b.match_yaw_var_rad2)
        if var_drift > var_meas:
            return False
        odometry = (a.query_yaw_rad - b.query_yaw_rad) - (a.match_yaw_rad - b.match_yaw_rad)
        r = float(wrap_angle((a.dyaw_rad - b.dyaw_rad) - odometry))
        return r * r <= self._chi2 * (var_meas + var_drift)

    def add(self, candidate: HeadingCandidate, entered: bool = False) -> list[HeadingCandidate]:
        """Add ``candidate`` (``entered``: it is in the graph already, a verified closure); return
        the candidates that enter the graph now, ``candidate`` itself among them when supported,
        oldest first. Candidates this pushed out of the pool unsupported are returned by
        :meth:`expired`."""
        candidate.entered = entered or not self.enabled
        if not self.enabled:
            return [] if entered else [candidate]
        cid = self._next_id
        self._next_id += 1
        self._graph.add_node(cid)
        for other_id, other in self._pool.items():
            if self.consistent(candidate, other):
                self._graph.add_edge(cid, other_id)
                other.support += 1
        self._pool[cid] = candidate
        out: list[HeadingCandidate] = []
        candidate.support = self._graph.degree(cid)
        # the new candidate, and every waiting one it is consistent with (its support grew)
        for node in [cid, *sorted(self._graph.neighbors(cid))]:
            if self._pool[node].entered or self._graph.degree(node) < self.min_support:
                continue
            closed = [node, *self._graph.neighbors(node)]
            clique, _ = nx.max_weight_clique(self._graph.subgraph(closed), weight=None)
            if len(clique) >= self.min_support + 1:
                for member in clique:
                    c = self._pool[member]
                    if not c.entered:
                        c.entered = True
                        out.append(c)
        out.sort(key=lambda c: c.query_t_s)
        self._expired.extend(self._trim())
        return out

    def _trim(self) -> list[HeadingCandidate]:
        gone: list[HeadingCandidate] = []
        while len(self._pool) > self.max_pool:
            oldest = min(self._pool)
            c = self._pool.pop(oldest)
            self._graph.remove_node(oldest)
            if not c.entered:
                gone.append(c)
        return gone

    def expired(self) -> list[HeadingCandidate]:
        """Candidates that left the pool unsupported since the last :meth:`add` (each once)."""
        gone, self._expired = self._expired, []
        return gone

    def pending(self) -> list[HeadingCandidate]:
        """Candidates still waiting for support, oldest first."""
        return [self._pool[i] for i in sorted(self._pool) if not self._pool[i].entered]

    def drain(self) -> list[HeadingCandidate]:
        """Every candidate still waiting (the flight is over: they never entered); the pool is
        emptied."""
        left = self.expired() + self.pending()
        self._pool.clear()
        self._graph.clear()
        return left


__all__ = ["HeadingCandidate", "HeadingConsistency"]
