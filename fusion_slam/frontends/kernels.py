"""numba kernels of the SNN-STDP front-end (private: arrays and scalars in, arrays out).

The rule they implement is documented in :mod:`fusion_slam.frontends.snn`; each kernel has a
plain numpy twin in ``tests/naive_snn.py`` that a test compares for >= 1,000 steps.

Layout: ``phi`` (N, M) C-contiguous is both Phi and Psi (identical under the rule); the row of
one input / error neuron is contiguous (M values), a coding neuron's column is a strided walk
that the error-neuron pass makes anyway (one pass over N per step does the error membranes,
Psi c, the Phi^T e part of W's post event and Phi / Psi's plasticity). ``w`` is (M, M). ``phi`` is
stored divided by the weight-decay factor ``scale[0]`` (true weight = ``scale[0] * stored``), so
the per-step decay ``1 - eta_d * lambda_2`` costs one multiplication instead of N x M.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fusion_slam._jit import NJIT

_RESCALE_BELOW = 0.5  # fold the decay factor into the stored weights when it falls below this
# Potentials and traces smaller than this are set to 0: they decay geometrically and would
# otherwise end in subnormal floats, which are ~100x slower to compute with.
TRACE_FLOOR = 1e-12


@njit(**NJIT)
def _run_ensemble(
    indptr: np.ndarray,
    indices: np.ndarray,
    phi: np.ndarray,
    w: np.ndarray,
    v_c: np.ndarray,
    v_e: np.ndarray,
    xc: np.ndarray,
    ye: np.ndarray,
    yq: np.ndarray,
    c_prev: np.ndarray,
    scale: np.ndarray,
    usage: np.ndarray,
    decay_m: float,
    decay_e: float,
    threshold: float,
    error_threshold: float,
    eta_c: float,
    eta_d: float,
    eta_w: float,
    a_p: float,
    a_n: float,
    decay_p: float,
    decay_n: float,
    lambda_2: float,
    consolidation_spikes: float,
    learning: bool,
    spikes: np.ndarray,
    n_err: np.ndarray,
) -> None:
    """Advance one ensemble by ``len(indptr) - 1`` steps, in place.

    ``indices[indptr[k]:indptr[k + 1]]`` are the (unique) active inputs of step k. ``phi`` is
    both Phi and Psi (they receive identical updates, see ``snn``). Writes the coding spikes into
    ``spikes`` (steps, M) uint8 and the error-spike count into ``n_err``. ``c_prev`` (M,) uint8
    holds the coding spikes of the previous step (read and updated). ``usage`` (M,) counts each
    coding neuron's spikes while learning (read and updated); with ``consolidation_spikes`` > 0
    the Phi / Psi increments of atom i are scaled by ``1 / (1 + usage_i / consolidation_spikes)``
    (usage before the step), with 0 they are not scaled.
    """
    n_in, m = phi.shape
    n_steps = indptr.shape[0] - 1
    b = np.empty(m)
    q = np.empty(m)
    j_c = np.empty(m)
    gain = np.ones(m)  # per-atom plasticity gain (consolidation)
    xg = np.empty(m)  # xc * gain
    c_idx = np.empty(m, dtype=np.int64)
    s_mark = np.zeros(n_in, dtype=np.uint8)
    g_c = 1.0 - decay_m
    g_e = 1.0 - decay_e
    ltp = eta_d * a_p
    ltd = eta_d * a_n
    ltp_w = eta_w * a_p
    ltd_w = eta_w * a_n
    weight_decay = 1.0 - eta_d * lambda_2
    # lazy decay of the error neurons: t_last[n] = the step (of this call) that last updated
    # neuron n (-1: the state it came in with); pow_*[g] = decay^g
    t_last = np.full(n_in, -1, dtype=np.int64)
    pow_e = np.empty(n_steps + 1)
    pow_n = np.empty(n_steps + 1)
    pow_e[0] = 1.0
    pow_n[0] = 1.0
    for g in range(1, n_steps + 1):
        pow_e[g] = pow_e[g - 1] * decay_e
        pow_n[g] = pow_n[g - 1] * decay_n
    for k in range(n_steps):
        sc = scale[0]
        inv = 1.0 / sc
        lo = indptr[k]
        hi = indptr[k + 1]
        # -- coding neurons: J = eta_c (Phi^T s + W c(k-1)) ------------------------------------
        for i in range(m):
            b[i] = 0.0
            j_c[i] = 0.0
        for a in range(lo, hi):
            n = indices[a]
            s_mark[n] = 1
            for i in range(m):
                b[i] += phi[n, i]
        for i in range(m):
            b[i] *= sc
        for jj in range(m):
            if c_prev[jj]:
                for i in range(m):
                    j_c[i] += w[i, jj]
        n_c = 0
        for i in range(m):
            v = decay_m * v_c[i] + g_c * (eta_c * (b[i] + j_c[i]))
            if abs(v) < TRACE_FLOOR:
                v = 0.0
            if v >= threshold:
                v = 0.0
                c_idx[n_c] = i
                n_c += 1
                spikes[k, i] = 1
            else:
                spikes[k, i] = 0
            v_c[i] = v
        if learning:
            # q = -(Phi^T (s + e) + W c(k)): the Phi^T s and W c parts now, Phi^T e in the loop
            for i in range(m):
                q[i] = -b[i]
            for t in range(n_c):
                jj = c_idx[t]
                for i in range(m):
                    q[i] -= w[i, jj]
            # pre trace of the coding spikes, including this step (same-bin pairs are LTP)
            for i in range(m):
                x = xc[i] * decay_p
                xc[i] = x if x >= TRACE_FLOOR else 0.0
            for t in range(n_c):
                xc[c_idx[t]] += 1.0
            if consolidation_spikes > 0.0:
                for i in range(m):
                    gain[i] = 1.0 / (1.0 + usage[i] / consolidation_spikes)
            for i in range(m):
                xg[i] = xc[i] * gain[i]
        # -- signed error neurons (J = Psi c(k) - s(k)), fused with Phi / Psi plasticity --------
        # Without coding spikes only the neurons with an input spike can change (the others
        # decay towards 0 and cannot reach a threshold): visit those, and let the rest catch up
        # their decay (potential and trace) when next visited.
        n_e = 0
        n_visit = n_in if n_c > 0 else hi - lo
        for a in range(n_visit):
            n = a if n_c > 0 else indices[lo + a]
            v = v_e[n]
            y = ye[n]
            gap = k - 1 - t_last[n]
            if gap > 0:
                v *= pow_e[gap]
                if abs(v) < TRACE_FLOOR:
                    v = 0.0
                if learning:  # (the traces only move while learning)
                    y *= pow_n[gap]
                    if abs(y) < TRACE_FLOOR:
                        y = 0.0
            t_last[n] = k
            acc = 0.0
            for t in range(n_c):
                acc += phi[n, c_idx[t]]
            v = decay_e * v + g_e * (sc * acc - s_mark[n])
            sign = 0.0
            if v >= error_threshold:
                sign = 1.0
            elif v <= -error_threshold:
                sign = -1.0
            if sign != 0.0:
                v = 0.0
                n_e += 1
            elif abs(v) < TRACE_FLOOR:
                v = 0.0
            v_e[n] = v
            if learning:
                if sign != 0.0:
                    f = sc * sign
                    for i in range(m):
                        q[i] -= f * phi[n, i]
                # LTD: pre c_m after post e_n (trace of strictly earlier error spikes)
                if y != 0.0:
                    f = ltd * y * inv
                    for t in range(n_c):
                        phi[n, c_idx[t]] += f * gain[c_idx[t]]
                # LTP: post e_n after (or with) pre c_m; dw = -eta_d A_p sign(e) X_c
                if sign != 0.0:
                    f = ltp * sign * inv
                    for i in range(m):
                        phi[n, i] -= f * xg[i]
                y = decay_n * y + sign
                ye[n] = y if abs(y) >= TRACE_FLOOR else 0.0
        n_err[k] = n_e
        if learning:
            # -- W: pre = c_j, post = q_i ---------------------------------------------------------
            for i in range(m):
                f = ltp_w * q[i]
                for jj in range(m):
                    w[i, jj] += f * xc[jj]
            for t in range(n_c):
                jj = c_idx[t]
                for i in range(m):
                    w[i, jj] -= ltd_w * yq[i]
            for i in range(m):
                y = decay_n * yq[i] + q[i]
                yq[i] = y if abs(y) >= TRACE_FLOOR else 0.0
            for t in range(n_c):
                usage[c_idx[t]] += 1.0
            # -- weight decay lambda_2 on Phi (= Psi): a lazy common factor -----------------------
            sc *= weight_decay
            if sc < _RESCALE_BELOW:
                for n in range(n_in):
                    for i in range(m):
                        phi[n, i] *= sc
                sc = 1.0
            scale[0] = sc
        for a in range(lo, hi):
            s_mark[indices[a]] = 0
        for i in range(m):
            c_prev[i] = spikes[k, i]
    # bring every error neuron up to the last step, so that the state is exact between calls
    for n in range(n_in):
        gap = n_steps - 1 - t_last[n]
        if gap > 0:
            v = v_e[n] * pow_e[gap]
            v_e[n] = v if abs(v) >= TRACE_FLOOR else 0.0
            if learning:
                y = ye[n] * pow_n[gap]
                ye[n] = y if abs(y) >= TRACE_FLOOR else 0.0


@njit(**NJIT)
def _encode_windows(
    indptr: np.ndarray,
    indices: np.ndarray,
    bins_per_window: int,
    count_from: int,
    phi: np.ndarray,
    w: np.ndarray,
    scale: np.ndarray,
    decay_m: float,
    threshold: float,
    eta_c: float,
    counts: np.ndarray,
) -> None:
    """Encode windows from rest with learning off; their coding-spike counts into ``counts``.

    Window p is the steps ``p * bins_per_window .. (p + 1) * bins_per_window - 1`` of the spike
    list (``indices[indptr[k]:indptr[k + 1]]`` the unique active inputs of step k; any integer
    dtype). Each window starts with the coding potentials and last spikes at zero; ``counts``
    (P, M) int64 receives coding neuron i's spikes in steps ``count_from ..`` of window p. With
    learning off the error neurons do not reach the coding neurons, so only the coding neurons
    are simulated, in ``_run_ensemble``'s order of operations (the same spikes, bit for bit).
    A bin whose active inputs are those of the bin before (a held radar image) re-uses its
    feed-forward drive ``Phi^T s``.
    """
    n_win = counts.shape[0]
    m = phi.shape[1]
    sc = scale[0]
    g_c = 1.0 - decay_m
    b = np.empty(m)
    j_c = np.empty(m)
    v_c = np.empty(m)
    c_prev = np.empty(m, dtype=np.uint8)
    for p in range(n_win):
        for i in range(m):
            v_c[i] = 0.0
            c_prev[i] = 0
            counts[p, i] = 0
        for kk in range(bins_per_window):
            k = p * bins_per_window + kk
            lo = indptr[k]
            hi = indptr[k + 1]
            same = kk > 0 and hi - lo == lo - indptr[k - 1]
            if same:
                for a in range(lo, hi):
                    if indices[a] != indices[a - (hi - lo)]:
                        same = False
                        break
            if not same:
                for i in range(m):
                    b[i] = 0.0
                for a in range(lo, hi):
                    n = indices[a]
                    for i in range(m):
                        b[i] += phi[n, i]
                for i in range(m):
                    b[i] *= sc
            for i in range(m):
                j_c[i] = 0.0
            for jj in range(m):
                if c_prev[jj]:
                    for i in range(m):
                        j_c[i] += w[i, jj]
            for i in range(m):
                v = decay_m * v_c[i] + g_c * (eta_c * (b[i] + j_c[i]))
                if abs(v) < TRACE_FLOOR:
                    v = 0.0
                if v >= threshold:
                    v = 0.0
                    c_prev[i] = 1
                    if kk >= count_from:
                        counts[p, i] += 1
                else:
                    c_prev[i] = 0
                v_c[i] = v
