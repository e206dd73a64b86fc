"""Front-end configuration: event/radar encoding, SNN-STDP ensembles, codes and proposals.

Defaults are the paper's Table I and Section III values. Settings the paper does not give are
marked "(ours)"; ``fusion_slam.frontends.snn`` documents what each one does.

Memory bound. The front-end state whose size the settings fix is estimated when the config is
built (:meth:`FrontendConfig.memory_bytes`): the averaging window (``average_window_s /
bin_us`` bins of int64 codes, eq. (8) `averaged`) and each ensemble's dictionaries (Phi (N, M) with
its initialisation temporaries, W (M, M), float64), for the fusion modality (the largest). A
config whose estimate exceeds half the machine's physical memory (the rule of
:mod:`fusion_slam.resources`) is refused with one :class:`ConfigError` line naming the setting
that dominates, before anything is allocated (``average_window_s: 100000`` asked for a 28.6 GiB
window).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from fusion_slam import resources
from fusion_slam.arguments import check_config_types
from fusion_slam.config._base import ConfigError, require_non_negative, require_positive

SCALINGS = ("welford", "ewma")
PRESETS = ("ours", "paper")
INITS = ("gaussian", "nonnegative", "smooth")


def _ensemble_bytes(n_inputs: int, n_coding: int) -> int:
    """Phi (N, M) and up to three initialisation temporaries of its size, W (M, M); float64."""
    return 8 * (4 * n_inputs * n_coding + n_coding * n_coding)


@dataclass(frozen=True)
class EnsembleConfig:
    """One SNN-STDP ensemble (M coding + N error LIF neurons)."""

    n_coding: int = 64  # M
    threshold: float = 0.3  # mu
    tau_m_s: float = 0.017  # membrane time constant
    eta_d: float = 3e-4  # STDP learning rate
    eta_c: float = 1.0  # coding rate
    a_p: float = 1.0  # LTP amplitude
    a_n: float = 0.8  # LTD amplitude
    tau_p_s: float = 0.0208  # LTP trace time constant
    tau_n_s: float = 0.008  # LTD trace time constant
    lambda_2: float = 1e-4  # weight decay (eq. (2) `lassodefdivc`)
    learning: bool = True
    # (ours) signed error neurons: a fine threshold and a slow membrane keep their rate linear in
    # the residual (the radar row of Table I); the coding neurons keep mu and tau_m above.
    error_threshold: float = 0.03
    error_tau_m_s: float = 0.17
    eta_w_factor: float = 1.0  # (ours) W's STDP rate is eta_d * eta_w_factor
    init_norm: float = 1.0  # (ours) column norm of the random initial Phi
    # (ours) initial Phi columns: "gaussian" N(0, 1) entries, "nonnegative" |N(0, 1)|, or
    # "smooth": |N(0, 1) noise on the input grid low-passed by a Gaussian of init_smooth_px|
    init: str = "gaussian"
    init_smooth_px: float = 6.0
    # (ours) consolidation: atom i's Phi / Psi learning rate is eta_d / (1 + u_i / this), u_i its
    # coding spikes so far while learning; 0 keeps eta_d (Table I). See fusion_slam.frontends.snn
    consolidation_spikes: float = 0.0

    def __post_init__(self) -> None:
        check_config_types(self, "ensemble")
        require_positive(
            "ensemble",
            n_coding=self.n_coding,
            threshold=self.threshold,
            tau_m_s=self.tau_m_s,
            eta_c=self.eta_c,
            tau_p_s=self.tau_p_s,
            tau_n_s=self.tau_n_s,
            error_threshold=self.error_threshold,
            error_tau_m_s=self.error_tau_m_s,
            init_norm=self.init_norm,
            init_smooth_px=self.init_smooth_px,
        )
        if self.init not in INITS:
            raise ConfigError(f"ensemble.init must be one of {INITS}, got '{self.init}'")
        require_non_negative(
            "ensemble",
            eta_d=self.eta_d,
            eta_w_factor=self.eta_w_factor,
            a_p=self.a_p,
            a_n=self.a_n,
            lambda_2=self.lambda_2,
            consolidation_spikes=self.consolidation_spikes,
        )


def _dvs_ensemble() -> EnsembleConfig:
    # (ours) eta_d 10x below Table I and smooth initial fields: see fusion_slam.frontends.snn
    return EnsembleConfig(threshold=0.3, tau_m_s=0.017, eta_d=3e-5, init="smooth")


def _radar_ensemble() -> EnsembleConfig:
    return EnsembleConfig(threshold=0.03, tau_m_s=0.17)


def _paper_ensemble(config: EnsembleConfig, threshold: float, tau_m_s: float) -> EnsembleConfig:
    return replace(
        config,
        n_coding=64,
        threshold=threshold,
        tau_m_s=tau_m_s,
        eta_d=3e-4,
        eta_c=1.0,
        a_p=1.0,
        a_n=0.8,
        tau_p_s=0.0208,
        tau_n_s=0.008,
        init="gaussian",
        consolidation_spikes=0.0,
    )


def _paper_fields(config: FrontendConfig) -> dict:
    """The fields that ``preset: paper`` sets (Table I and Section III)."""
    return {
        "bin_us": 5000,
        "dvs_rows": 65,
        "dvs_cols": 86,
        "radar_width": 15,
        "radar_height": 30,
        "dvs_patches": (1, 1),
        "dvs": _paper_ensemble(config.dvs, 0.3, 0.017),
        "radar": _paper_ensemble(config.radar, 0.03, 0.17),
        "average_window_s": 0.1,
        "code_rate_hz": 10.0,
        "scaling": "welford",
        "fusion_dvs_weight": 1.0,
        "sequence_length": 1,
        "reencode_drift": 0.0,
    }


@dataclass(frozen=True)
class FrontendConfig:
    """Encoding, ensembles, code averaging/scaling and loop-closure proposals."""

    bin_us: int = 5000  # delta T_DVS
    dvs_rows: int = 65
    dvs_cols: int = 86
    radar_width: int = 15  # W_r (lateral bins)
    radar_height: int = 30  # H_r (forward bins)
    radar_max_x_m: float = 10.0  # lateral extent; x in [-max_x/2, max_x/2) is mapped to [0, W_r)
    radar_max_y_m: float = 10.0
    # (ours) spatially pooled DVS codes: one ensemble (dvs.n_coding neurons) per patch of a
    # rows x cols grid of patches of the 65 x 86 input, per polarity; (1, 1) is the paper's
    dvs_patches: tuple[int, int] = (1, 1)
    dvs: EnsembleConfig = field(default_factory=_dvs_ensemble)
    radar: EnsembleConfig = field(default_factory=_radar_ensemble)
    average_window_s: float = 0.1  # delta T_avg
    code_rate_hz: float = 10.0  # f_s
    scaling: str = "ewma"  # online standard scaling: "welford" or "ewma" (frontends.codes)
    scaling_ewma_alpha: float = 0.01  # weight of the newest code in the "ewma" mean / variance
    scaling_eps: float = 20.0  # (ours) std floor (Hz): 2 spikes per 100 ms window
    # (ours) factor on each DVS polarity's block of a scaled *fusion* code. Scaled elements have
    # unit variance, so the two DVS blocks (128 elements) would weigh twice the radar's 64 in
    # the cosine; 1/sqrt(2) gives the camera and the radar the same weight (1: plain concatenation)
    fusion_dvs_weight: float = 0.7071067811865476
    theta_fusion: float = 0.6
    theta_dvs: float = 0.6
    theta_radar: float = 0.65
    exclude_recent_s: float = 10.0  # do not match codes younger than this
    top_k: int = 8  # proposals per node; ICP verification is strict, so more only buys closures
    # (ours) sequence matching (frontends.proposals): score a past code by the mean similarity of
    # the last sequence_length queries with the codes before it, best over the relative speeds
    # sequence_slopes. It counts the proposer's codes: every 10 Hz code in
    # benchmarks/place_recognition.py, the keyframes (about 0.5 m apart) in the pipeline.
    # 1 (default) is the paper's single-code matching.
    sequence_length: int = 1
    sequence_slopes: tuple[float, ...] = (0.8, 1.0, 1.25)
    # (ours) re-encoding of stored places (frontends.proposals.ReencodingProposer): each stored
    # place keeps its input spikes of the last reencode_span_s (the code window and a warm-up
    # before it, so a place's memory does not grow with the flight); the proposer's codes are
    # these inputs encoded from rest with learning off by the current dictionaries, and every
    # stored code is encoded again once any ensemble's [Phi, W] has moved by more than
    # reencode_drift (relative Frobenius norm) since the stored codes were last encoded.
    # 0 (default) is off: the proposer keeps the live codes as they were when stored. 0.05
    # measured with benchmarks/code_drift.py (seed 0, fusion-code AUC off -> on): seq1 0.625 ->
    # 0.629, seq2 0.0044 -> 0.058, seq3 0.194 -> 0.272; but end to end (fusion / gtsam, seed 0)
    # MAE_L seq1 0.026 -> 0.035 m, seq2 0.108 -> 0.125 m (seq3 0.121 -> 0.099 m) at 2/3 of the
    # real-time factor, and each re-encoding covers every stored place: off until it pays.
    # The window codes have their own on-line scaler, "welford" (all codes weighed equally) by
    # default: re-encoding already follows the dictionary, and an exponential window would
    # re-scale every old place with the statistics of the last few seconds' places.
    reencode_drift: float = 0.0
    reencode_span_s: float = 0.5
    reencode_scaling: str = "welford"
    seed: int = 0
    # "ours": the fields as set; "paper": the paper's network and codes whatever the fields say
    # (Table I in both ensembles, DVS eta_d 3e-4 included; no consolidation; 64 coding neurons;
    # Gaussian initial Phi; Welford scaling of all codes; plain concatenation in the fusion
    # code). The settings the paper does not give (error neurons, scaling_eps) are kept.
    preset: str = "ours"

    def __post_init__(self) -> None:
        check_config_types(self, "frontend")
        if self.preset not in PRESETS:
            raise ConfigError(f"frontend.preset must be one of {PRESETS}, got '{self.preset}'")
        if self.preset == "paper":
            for name, value in _paper_fields(self).items():
                object.__setattr__(self, name, value)
        require_positive(
            "frontend",
            bin_us=self.bin_us,
            dvs_rows=self.dvs_rows,
            dvs_cols=self.dvs_cols,
            radar_width=self.radar_width,
            radar_height=self.radar_height,
            radar_max_x_m=self.radar_max_x_m,
            radar_max_y_m=self.radar_max_y_m,
            average_window_s=self.average_window_s,
            code_rate_hz=self.code_rate_hz,
            top_k=self.top_k,
            sequence_length=self.sequence_length,
            scaling_eps=self.scaling_eps,
            fusion_dvs_weight=self.fusion_dvs_weight,
        )
        require_non_negative(
            "frontend", exclude_recent_s=self.exclude_recent_s, reencode_drift=self.reencode_drift
        )
        if self.scaling not in SCALINGS:
            raise ConfigError(f"frontend.scaling must be one of {SCALINGS}, got '{self.scaling}'")
        if self.reencode_scaling not in SCALINGS:
            raise ConfigError(
                f"frontend.reencode_scaling must be one of {SCALINGS}, got '{self.reencode_scaling}'"
            )
        if not 0.0 < self.scaling_ewma_alpha <= 1.0:
            raise ConfigError(
                f"frontend.scaling_ewma_alpha must be in (0, 1], got {self.scaling_ewma_alpha}"
            )
        patches = tuple(self.dvs_patches)
        if len(patches) != 2 or not all(
            isinstance(v, int) and 1 <= v <= n
            for v, n in zip(patches, (self.dvs_rows, self.dvs_cols))
        ):
            raise ConfigError(
                f"frontend.dvs_patches must be two integers (patch rows, patch columns) between 1 "
                f"and the DVS grid's rows / columns, got {self.dvs_patches}"
            )
        if not self.sequence_slopes or not all(v > 0 for v in self.sequence_slopes):
            raise ConfigError(
                f"frontend.sequence_slopes must be positive numbers, got {self.sequence_slopes}"
            )
        for name in ("theta_fusion", "theta_dvs", "theta_radar"):
            if not -1.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"frontend.{name} must be in [-1, 1], got {getattr(self, name)}")
        for name, span_us in (
            ("average_window_s", self.average_window_s * 1e6),
            ("code_rate_hz", 1e6 / self.code_rate_hz),
            ("reencode_span_s", self.reencode_span_s * 1e6),
        ):
            steps = span_us / self.bin_us
            if round(steps) < 1 or abs(steps - round(steps)) > 1e-6:
                raise ConfigError(
                    f"frontend.{name} must span a whole number (>= 1) of bin_us={self.bin_us} bins"
                )
        self._check_memory()

    def memory_bytes(self) -> dict[str, int]:
        """Estimated bytes of the state the settings size (fusion modality), by the settings that
        size it (see the module docstring)."""
        code_size = 2 * self.dvs.n_coding + self.radar.n_coding
        return {
            "average_window_s": 8 * self.window_bins * code_size,
            "dvs": 2 * _ensemble_bytes(self.dvs_rows * self.dvs_cols, self.dvs.n_coding),
            "radar": _ensemble_bytes(self.radar_width * self.radar_height, self.radar.n_coding),
        }

    def _check_memory(self) -> None:
        """Refuse a config whose state would not fit (the rule of the module docstring)."""
        parts = self.memory_bytes()
        need = sum(parts.values())
        shortfall = resources.memory_shortfall(need)
        if shortfall is None:
            return
        largest = max(parts, key=parts.__getitem__)
        setting = {
            "average_window_s": f"frontend.average_window_s = {self.average_window_s:g} s "
            f"({self.window_bins} bins of {self.bin_us} us)",
            "dvs": f"frontend.dvs_rows x dvs_cols = {self.dvs_rows} x {self.dvs_cols} with "
            f"frontend.dvs.n_coding = {self.dvs.n_coding}",
            "radar": f"frontend.radar_width x radar_height = {self.radar_width} x "
            f"{self.radar_height} with frontend.radar.n_coding = {self.radar.n_coding}",
        }[largest]
        gib = resources.GIB
        raise ConfigError(
            f"{setting} needs about {parts[largest] / gib:.1f} GiB (front end in all: "
            f"{need / gib:.1f} GiB), {shortfall}"
        )

    @property
    def window_bins(self) -> int:
        """Bins in the averaging window ``average_window_s``."""
        return int(round(self.average_window_s * 1e6 / self.bin_us))

    @property
    def reencode_span_bins(self) -> int:
        """Bins of input a re-encodable place keeps: ``reencode_span_s``, at least the code
        window ``average_window_s``."""
        return max(int(round(self.reencode_span_s * 1e6 / self.bin_us)), self.window_bins)

    @property
    def code_period_bins(self) -> int:
        """Bins between two code samples (``1 / code_rate_hz``)."""
        return int(round(1e6 / self.code_rate_hz / self.bin_us))

    def theta(self, modality: str) -> float:
        """Similarity threshold of ``modality`` ('fusion', 'dvs' or 'radar')."""
        return {"fusion": self.theta_fusion, "dvs": self.theta_dvs, "radar": self.theta_radar}[
            modality
        ]
