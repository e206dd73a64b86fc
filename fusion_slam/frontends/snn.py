r"""One SNN-STDP ensemble (paper Fig. 1): M coding and N signed error LIF neurons, learning on line.

Time is discrete in bins of ``dt`` (5 ms); every spike train is binary per bin. For input spikes
``s(k)`` (N,), coding spikes ``c(k)`` (M,) and error spikes ``e(k)`` (N,) in {-1, 0, +1}:

Neurons (eq. (1) `liff`, integrated exactly for J held over a bin, ``d = exp(-dt / tau)``)
    coding  ``J_c(k) = eta_c (Phi^T s(k) + W c(k-1))``, ``V_c <- d_m V_c + (1 - d_m) J_c``; a
    neuron with ``V_c >= mu`` spikes and is reset to 0.
    error   ``J_e(k) = Psi c(k) - s(k)``, ``V_e <- d_e V_e + (1 - d_e) J_e``; ``e = +1`` and reset
    when ``V_e >= mu_e``, ``e = -1`` and reset when ``V_e <= -mu_e``. A signed error neuron is a
    pair of ON/OFF LIF neurons (ON driven by ``Psi c - s``, OFF by ``s - Psi c``) sharing a reset.
    Coding neurons use Table I's ``mu, tau_m``; error neurons ``mu_e = 0.03, tau_e = 0.17 s``
    (the radar row of Table I), which keeps their rate linear in the residual (gain
    ``(1 - d_e) / mu_e ~ 1`` per bin, dead zone ~``mu_e``) for both modalities.

STDP (eqs. (3) `stdppp`, (4) `stdppp2`), pair-based, exponential traces, ``tau = t_post - t_pre``
    A pre trace ``X`` (decay ``tau_p``) includes the current bin; a post trace ``Y`` (decay
    ``tau_n``) holds strictly earlier bins. On a post event of strength ``b_i``:
    ``w_ij += eta_d A_p b_i X_j``; on a pre event ``a_j``: ``w_ij -= eta_d A_n a_j Y_i``. So each
    pre/post pair counts once, and a same-bin pair counts as ``tau = 0`` (potentiation).

    ================  ==========================  ==================================  ========
    matrix            pre                         post                                sign
    ================  ==========================  ==================================  ========
    ``Psi`` (N, M)    coding spike ``c_m``        error spike ``e_n`` (+1 / -1)       ``-``
    ``Phi`` (N, M)    coding spike ``c_m``        error spike ``e_n`` at input ``n``  ``-``
    ``W`` (M, M)      coding spike ``c_j``        feedback ``q_i`` at coding ``i``    ``+``
    ================  ==========================  ==================================  ========

    ``Delta psi_nm = Delta phi_nm = -eta_d kappa(tau) e_n``: an over-reconstruction (``e = +1``)
    just after ``c_m`` depresses the weight, an under-reconstruction potentiates it. The event
    ``q_i = -(Phi^T (s + e) + W c)_i`` is what reaches coding neuron ``i`` through its synapses in
    the bin: input and error spikes through its feed-forward weights, coding spikes through ``W``.
    After each bin ``Phi, Psi <- (1 - eta_d lambda_2) (Phi, Psi)`` (weight decay, eq.
    (2) `lassodefdivc`). W's rate is ``eta_d * eta_w_factor`` (1 by default: the same rule). With
    learning off nothing plastic changes (weights and traces are frozen). Potentials and traces
    below 1e-12 in magnitude are set to 0 (``kernels.TRACE_FLOOR``: no subnormal arithmetic).

Why this does what the paper says (rate level)
    For rates ``r`` per bin, the mean STDP change per bin is ``eta_d k <r_pre r_post>`` with
    ``k = A_p / (1 - d_p) - A_n d_n / (1 - d_n) ~ 3.8 > 0`` (Table I) plus timing terms, and the
    error rate is ``e_bar ~ Psi c_bar - s_bar``. Hence

    - ``Delta Phi = Delta Psi ~ -eta_d k (Phi c_bar - s_bar) c_bar^T - eta_d lambda_2 Phi``: gradient
      descent on ``||Phi c - s||^2 + lambda_2 / k ||Phi||_F^2``: Phi becomes a dictionary;
    - ``Delta W ~ -eta_d k (W + Phi^T Psi) <c c^T>``: a least-squares regression whose fixed point
      ``W = -Phi^T Psi`` does not depend on the code statistics: LCA lateral inhibition;
    - with ``W = -Phi^T Phi`` the coding drive is ``J = Phi^T (s - Phi c)`` and an LIF rate is
      ``c_bar ~ g (J - mu / 2)`` above threshold (``g = (1 - d_m) / mu``), 0 below: the KKT
      conditions of ``min_c>=0 ||Phi c - s||^2 / 2 + lambda_1 ||c||_1 + ||c||^2 / (2 g)`` with
      ``lambda_1 ~ mu / 2`` (the spiking LCA of Rozell et al. 2008 and Tang et al. 2017).

    Measured (tests/test_frontend_learning.py): on repeating patterns the reconstruction error
    falls from ~0.98 to ~0.28 of ``||s_bar||``, each pattern gets an atom (cosine > 0.8) and
    ``corr(W, -Phi^T Phi) ~ 0.95``. W is only approximately the Gram matrix: timing correlations
    (input fluctuations drive the coding spikes that follow) bias the regression, and with the
    sparse simulated DVS input (~2 coding spikes per bin) W lags Phi (correlation ~0.5).

    Phi and Psi see the same pairs and get the same increments, so starting from ``Psi = Phi``
    they stay equal at all times (the fixed point of the paper's theory, here by construction);
    the implementation therefore keeps one matrix for both, halving memory traffic.

Consolidation (ours, ``consolidation_spikes`` = u0 > 0; 0 is Table I's constant rate)
    Atom i's Phi / Psi increments are scaled by ``1 / (1 + u_i / u0)``, ``u_i`` the spikes coding
    neuron i has fired while learning (before the bin): an atom's rate decays like ``u0 / u_i``
    with its use (a per-atom Robbins-Monro schedule: an atom's value is then roughly the average
    of everything it has explained), while atoms that have seldom fired keep learning, so new
    places still get atoms. W keeps the rate ``eta_d * eta_w_factor``: it tracks ``-Phi^T Phi``
    of the slowing dictionary. Why: with a constant rate the dictionary keeps moving at the same
    speed for the whole flight, so a place coded in the first seconds gets a different code on
    its revisit minutes later (``benchmarks/code_drift.py`` measures the cosine of one window's
    codes re-encoded at 10 s, 60 s and 280 s). Measured there (seed 0, u0 = 50 in both sensors'
    ensembles): seq2's fused raw-rate cosine 10 s / 280 s rises from 0.81 to 0.96 (60 s / 280 s:
    0.90 to 0.99), seq2's fusion AUC from 0.0044 to 0.025 (learning off after 10 s: 0.039) and
    seq1's from 0.625 to 0.692 (u0 = 200: seq2 0.035). Off by default until it is measured on every sequence and seed.
    The on-line scaler drifts too: the same frozen code scaled at 10 s and 280 s has cosine 0.88.

Initialisation (``init``; see ``initial_dictionary``)
    ``Phi`` has random columns of norm ``init_norm``: i.i.d. Gaussian (radar), or for the DVS
    ensembles ``|noise|`` low-passed on the 65 x 86 grid by a Gaussian of ``init_smooth_px``
    (random smooth non-negative fields). ``Psi = Phi``; ``W = -Phi^T Phi`` (the fixed point for the
    initial dictionary). Why smooth fields for the DVS: an 86 x 65 simulated DVS gives ~50 events
    per 5 ms bin (1 % of the pixels); i.i.d. random atoms then barely correlate with any input
    (cos ~ 1 / sqrt(N)), the coding neurons stay near threshold and their codes carry no place
    information (AP ~0.01 on the simulated seq1), while smooth fields pool events over regions
    (AP ~0.4). DVS learning uses eta_d = 3e-5, 10x below Table I: at 3e-4 (in this
    implementation's units: rates per 5 ms bin, unnormalised traces) the DVS dictionary drifts
    faster than the drone revisits places and seq1's DVS AP falls to ~0.03.

Cost per bin is event-driven: rows of Phi for active inputs and error spikes (M each), columns of
Phi / Psi / W for coding spikes (N or M each), O(N) for the error membranes and their trace, and
O(M^2) for W's potentiation; the weight decay is a common lazy factor (see ``kernels``).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from fusion_slam.config.frontend import EnsembleConfig
from fusion_slam.frontends.errors import FrontendError
from fusion_slam.frontends.kernels import _encode_windows, _run_ensemble

log = logging.getLogger(__name__)


def initial_dictionary(
    n: int,
    m: int,
    config: EnsembleConfig,
    rng: np.random.Generator,
    grid_shape: tuple[int, int] | None = None,
    name: str = "ensemble",
) -> np.ndarray:
    """Random initial Phi (n, m) of kind ``config.init``, columns of norm ``config.init_norm``.

    ``"smooth"`` needs the input grid ``grid_shape`` (rows, cols) with ``rows * cols == n``.
    """
    if config.init == "smooth":
        if grid_shape is None or grid_shape[0] * grid_shape[1] != n:
            raise FrontendError(
                f"ensemble '{name}': init 'smooth' needs a grid_shape with {n} pixels, "
                f"got {grid_shape}"
            )
        from scipy.ndimage import gaussian_filter

        noise = rng.standard_normal((m, *grid_shape))
        fields = [gaussian_filter(z, config.init_smooth_px, mode="reflect") for z in noise]
        phi = np.abs(np.array(fields).reshape(m, n).T)
    else:
        phi = rng.standard_normal((n, m))
        if config.init == "nonnegative":
            phi = np.abs(phi)
    return phi * (config.init_norm / np.linalg.norm(phi, axis=0))


class SnnEnsemble:
    """M coding + N error LIF neurons with STDP on Phi, W and Psi; state lives in the object.

    ``run(indptr, indices)`` advances one bin per ``indptr`` interval: the active (unique) input
    indices of bin k are ``indices[indptr[k]:indptr[k + 1]]``. ``bin_s`` is the bin length (s).
    """

    def __init__(
        self,
        n_inputs: int,
        config: EnsembleConfig,
        bin_s: float,
        seed: int = 0,
        name: str = "ensemble",
        grid_shape: tuple[int, int] | None = None,
    ) -> None:
        if int(n_inputs) < 1:
            raise FrontendError(f"ensemble '{name}': n_inputs must be >= 1, got {n_inputs}")
        if not bin_s > 0:
            raise FrontendError(f"ensemble '{name}': bin_s must be > 0, got {bin_s}")
        self.name = name
        self.config = config
        self.bin_s = float(bin_s)
        self.learning = bool(config.learning)
        n, m = int(n_inputs), int(config.n_coding)
        phi = initial_dictionary(n, m, config, np.random.default_rng(seed), grid_shape, name)
        self._phi = np.ascontiguousarray(phi)
        self._w = np.ascontiguousarray(-(phi.T @ phi))
        self._scale = np.ones(1)
        self.v_c = np.zeros(m)
        self.v_e = np.zeros(n)
        self.xc = np.zeros(m)
        self.ye = np.zeros(n)
        self.yq = np.zeros(m)
        self.c_prev = np.zeros(m, dtype=np.uint8)
        self.usage = np.zeros(m)  # coding spikes per neuron while learning (consolidation)
        self.n_steps = 0
        self.n_coding_spikes = 0
        self.n_error_spikes = 0
        self._decay_m = math.exp(-bin_s / config.tau_m_s)
        self._decay_e = math.exp(-bin_s / config.error_tau_m_s)
        self._decay_p = math.exp(-bin_s / config.tau_p_s)
        self._decay_n = math.exp(-bin_s / config.tau_n_s)

    # -- weights (true values: the stored Phi / Psi times the lazy decay factor) ------------------
    @property
    def n_inputs(self) -> int:
        """N: input size (= number of error neurons)."""
        return int(self._phi.shape[0])

    @property
    def n_coding(self) -> int:
        """M: number of coding neurons."""
        return int(self._phi.shape[1])

    @property
    def phi(self) -> np.ndarray:
        """Dictionary Phi (N, M) (a copy)."""
        return self._phi * self._scale[0]

    @property
    def psi(self) -> np.ndarray:
        """Error-neuron weights Psi (N, M) (a copy; equal to Phi, whose storage it shares)."""
        return self._phi * self._scale[0]

    @property
    def w(self) -> np.ndarray:
        """Lateral weights W (M, M) (a copy)."""
        return self._w.copy()

    def set_weights(self, phi: np.ndarray, w: np.ndarray | None = None) -> None:
        """Replace Phi (= Psi) and W (default ``-phi^T phi``)."""
        phi = np.asarray(phi, dtype=np.float64)
        if phi.shape != (self.n_inputs, self.n_coding):
            raise FrontendError(
                f"ensemble '{self.name}': phi must be ({self.n_inputs}, {self.n_coding}), "
                f"got {phi.shape}"
            )
        w = -(phi.T @ phi) if w is None else np.asarray(w, dtype=np.float64)
        if w.shape != (self.n_coding, self.n_coding):
            raise FrontendError(
                f"ensemble '{self.name}': w must be ({self.n_coding}, {self.n_coding}), got {w.shape}"
            )
        self._phi = np.ascontiguousarray(phi.copy())
        self._w = np.ascontiguousarray(w.copy())
        self._scale[0] = 1.0

    def at_rest(self) -> SnnEnsemble:
        """A copy with these weights and usage, potentials, traces and last spikes at zero (to
        encode an input window on its own, e.g. with ``run(..., learning=False)``)."""
        twin = object.__new__(SnnEnsemble)
        twin.__dict__ = {
            k: (v.copy() if isinstance(v, np.ndarray) else v)
            for k, v in self.__dict__.items()
            if k != "run"  # (a wrapper a benchmark may have put on this instance)
        }
        for name in ("v_c", "v_e", "xc", "ye", "yq", "c_prev"):
            getattr(twin, name)[:] = 0
        return twin

    def reconstruct(self, code_rate: np.ndarray) -> np.ndarray:
        """``Phi c``: the input rate (spikes per bin) that coding rates ``code_rate`` explain."""
        return self.phi @ np.asarray(code_rate, dtype=np.float64).T

    # -- simulation --------------------------------------------------------------------------------
    def run(
        self, indptr: np.ndarray, indices: np.ndarray, learning: bool | None = None
    ) -> np.ndarray:
        """Advance ``len(indptr) - 1`` bins; return the coding spikes (bins, M) uint8."""
        indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        indices = np.ascontiguousarray(indices, dtype=np.int64)
        n_steps = indptr.shape[0] - 1
        if n_steps < 0 or indptr[0] != 0 or indptr[-1] != indices.shape[0]:
            raise FrontendError(f"ensemble '{self.name}': indptr does not frame indices")
        if indices.size and (indices.min() < 0 or indices.max() >= self.n_inputs):
            raise FrontendError(
                f"ensemble '{self.name}': input index {int(indices.max())} out of range for "
                f"n_inputs={self.n_inputs} (input size does not match the ensemble)"
            )
        spikes = np.zeros((max(n_steps, 0), self.n_coding), dtype=np.uint8)
        if n_steps <= 0:
            return spikes
        n_err = np.zeros(n_steps, dtype=np.int64)
        cfg = self.config
        _run_ensemble(
            indptr,
            indices,
            self._phi,
            self._w,
            self.v_c,
            self.v_e,
            self.xc,
            self.ye,
            self.yq,
            self.c_prev,
            self._scale,
            self.usage,
            self._decay_m,
            self._decay_e,
            float(cfg.threshold),
            float(cfg.error_threshold),
            float(cfg.eta_c),
            float(cfg.eta_d),
            float(cfg.eta_d * cfg.eta_w_factor),
            float(cfg.a_p),
            float(cfg.a_n),
            self._decay_p,
            self._decay_n,
            float(cfg.lambda_2),
            float(cfg.consolidation_spikes),
            self.learning if learning is None else bool(learning),
            spikes,
            n_err,
        )
        self.n_steps += n_steps
        self.n_coding_spikes += int(spikes.sum())
        self.n_error_spikes += int(n_err.sum())
        return spikes

    def encode_windows(
        self, indptr: np.ndarray, indices: np.ndarray, bins_per_window: int, count_from: int
    ) -> np.ndarray:
        """Coding-spike counts (P, M) int64 of P windows of ``bins_per_window`` bins each, every
        one encoded from rest with learning off (what ``at_rest().run(..., learning=False)`` gives
        window by window, without touching this ensemble's state), counted from bin
        ``count_from`` of each window. ``indptr`` frames the P * bins_per_window bins."""
        indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        indices = np.ascontiguousarray(indices)
        k = int(bins_per_window)
        if k < 1 or (indptr.shape[0] - 1) % k or not 0 <= int(count_from) < k:
            raise FrontendError(
                f"ensemble '{self.name}': {indptr.shape[0] - 1} bins are not whole windows of "
                f"{bins_per_window} bins counted from bin {count_from}"
            )
        if indptr[0] != 0 or indptr[-1] != indices.shape[0]:
            raise FrontendError(f"ensemble '{self.name}': indptr does not frame indices")
        if indices.size and int(indices.max()) >= self.n_inputs:
            raise FrontendError(f"ensemble '{self.name}': input index out of range")
        counts = np.zeros(((indptr.shape[0] - 1) // k, self.n_coding), dtype=np.int64)
        cfg = self.config
        _encode_windows(
            indptr,
            indices,
            k,
            int(count_from),
            self._phi,
            self._w,
            self._scale,
            self._decay_m,
            float(cfg.threshold),
            float(cfg.eta_c),
            counts,
        )
        return counts

    def dictionary_state(self) -> list[np.ndarray]:
        """The weights a code depends on, ``[Phi, W]`` (copies)."""
        return [self.phi, self.w]


class PatchEnsembles:
    """One SNN-STDP ensemble per patch of a ``rows x cols`` input grid (ours: spatially pooled
    codes, ``frontend.dvs_patches``), run as one: ``run`` takes and returns what
    :meth:`SnnEnsemble.run` does over the whole grid (flat index ``row * cols + col``), the coding
    spikes concatenated patch by patch (row-major over the patch grid), ``config.n_coding`` each.
    Patch edges are ``floor(k * rows / patch_rows)`` (and the same for columns); patch p's seed
    is ``100 * seed + p + 1``.
    """

    def __init__(
        self,
        rows: int,
        cols: int,
        patches: tuple[int, int],
        config: EnsembleConfig,
        bin_s: float,
        seed: int = 0,
        name: str = "ensemble",
    ) -> None:
        pr, pc = int(patches[0]), int(patches[1])
        if not (1 <= pr <= rows and 1 <= pc <= cols):
            raise FrontendError(f"ensemble '{name}': {patches} patches on a {rows} x {cols} grid")
        r_edge = np.arange(pr + 1) * rows // pr
        c_edge = np.arange(pc + 1) * cols // pc
        r = np.arange(rows)[:, None]
        c = np.arange(cols)[None, :]
        pr_of = np.searchsorted(r_edge, r, side="right") - 1
        pc_of = np.searchsorted(c_edge, c, side="right") - 1
        self._patch_of = (pr_of * pc + pc_of).ravel().astype(np.int64)
        width = np.diff(c_edge)[pc_of]
        self._local_of = ((r - r_edge[pr_of]) * width + (c - c_edge[pc_of])).ravel()
        self.name = name
        self.config = config
        self.patches = [
            SnnEnsemble(
                int(np.diff(r_edge)[i] * np.diff(c_edge)[j]),
                config,
                bin_s,
                seed=100 * seed + i * pc + j + 1,
                name=f"{name}[{i},{j}]",
                grid_shape=(int(np.diff(r_edge)[i]), int(np.diff(c_edge)[j])),
            )
            for i in range(pr)
            for j in range(pc)
        ]
        self.n_inputs = rows * cols
        self.n_coding = sum(e.n_coding for e in self.patches)

    def at_rest(self) -> PatchEnsembles:
        """A copy whose patches are :meth:`SnnEnsemble.at_rest` copies."""
        twin = object.__new__(PatchEnsembles)
        twin.__dict__ = {k: v for k, v in self.__dict__.items() if k != "run"}
        twin.patches = [e.at_rest() for e in self.patches]
        return twin

    def run(
        self, indptr: np.ndarray, indices: np.ndarray, learning: bool | None = None
    ) -> np.ndarray:
        """Advance every patch ``len(indptr) - 1`` bins; the coding spikes (bins, n_coding)."""
        indptr = np.asarray(indptr, dtype=np.int64)
        indices = np.asarray(indices, dtype=np.int64)
        if indices.size and (indices.min() < 0 or indices.max() >= self.n_inputs):
            raise FrontendError(
                f"ensemble '{self.name}': input index out of range for n_inputs={self.n_inputs}"
            )
        out = [
            ens.run(sub_ptr, local, learning)
            for ens, (sub_ptr, local) in zip(
                self.patches, self._split(indptr, indices), strict=True
            )
        ]
        return np.concatenate(out, axis=1)

    def encode_windows(
        self, indptr: np.ndarray, indices: np.ndarray, bins_per_window: int, count_from: int
    ) -> np.ndarray:
        """:meth:`SnnEnsemble.encode_windows` of every patch, concatenated as in :meth:`run`."""
        indptr = np.asarray(indptr, dtype=np.int64)
        indices = np.asarray(indices)
        if indices.size and int(indices.max()) >= self.n_inputs:
            raise FrontendError(
                f"ensemble '{self.name}': input index out of range for n_inputs={self.n_inputs}"
            )
        out = [
            ens.encode_windows(sub_ptr, local, bins_per_window, count_from)
            for ens, (sub_ptr, local) in zip(
                self.patches, self._split(indptr, indices), strict=True
            )
        ]
        return np.concatenate(out, axis=1)

    def _split(
        self, indptr: np.ndarray, indices: np.ndarray
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per patch: the bin pointers (n_bins + 1,) and patch-local input indices of the
        spikes ``indptr`` / ``indices`` (CSR over bins) that fall in that patch."""
        n_bins = indptr.shape[0] - 1
        bins = np.repeat(np.arange(max(n_bins, 0)), np.diff(indptr))
        patch = self._patch_of[indices]
        local = self._local_of[indices]
        out = []
        for p in range(len(self.patches)):
            mine = patch == p
            sub_ptr = np.searchsorted(bins[mine], np.arange(n_bins + 1), side="left")
            out.append((sub_ptr, local[mine]))
        return out

    def dictionary_state(self) -> list[np.ndarray]:
        """``[Phi, W]`` of every patch."""
        return [a for e in self.patches for a in e.dictionary_state()]
