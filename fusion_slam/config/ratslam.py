"""RatSLAM back-end configuration: OpenRatSLAM (davidmball/ratslam) tuned for the warehouse flights.

Every OpenRatSLAM deployment ships its own config file; the defaults here are this one's (the
simulated 24 x 16 m warehouse, a drone at ~0.65 m/s, EKF odometry and place codes at 10 Hz).
:func:`openratslam_defaults` gives OpenRatSLAM's own values.

Where a value comes from:

- pose cells: the fallbacks in ``PosecellNetwork::PosecellNetwork`` (src/ratslam/posecell_network.cpp),
  i.e. what OpenRatSLAM uses when a config file does not set the key; ``PC_CELLS_TO_AVG`` (3) and the
  "no injection into the 10 newest templates" rule are hard-coded there.
- experience map: the fallbacks in ``ExperienceMap::ExperienceMap`` (src/ratslam/experience_map.cpp).
- intensity-profile view templates: ``config/config_irataus.txt`` (60 x 20 template, shift 4, step 1,
  threshold 0.03). The code fallbacks (``template_x_size`` 1, ``vt_shift_match`` 25, ``vt_step_match``
  5) are placeholders that only make sense with a config file's template size.
- cosine threshold for place codes: the paper's theta (0.6 for DVS-only and DVS-Radar).

Changed for the warehouse, each with the measurement behind it (simulated seq1 seed 0, 146 s,
odometry MAE_L 0.19 m; seq2 seed 0, 290 s, odometry 0.40 m; back-end replayed on the recorded
keyframes; "false" = a closure joining poses > 1 m apart in ground truth):

- ``pc_cell_x_size_m`` 1.0 -> 0.2 m. With 1 m cells OpenRatSLAM's ``exp_delta_pc_threshold`` of 2
  cells accepts a view match up to ~2 m away, and the place codes alias at the rack pitch: for
  same-heading pairs >10 s apart, cosine > 0.6 for 0-2 % of pairs 0.5-2 m apart but 3 % of pairs
  2-4 m apart (codes of one place agree in 21-58 % of pairs < 0.25 m apart). In the first 40 s of
  seq1 (no revisit at all) all 10 accepted closures were false, 3.2-6.8 m. Small cells also cure
  lattice pinning: at 0.065 m per update a 1 m-cell packet moves 0.065 cells per update and
  covers only 86 % of the commanded distance (0.2 m: 0.33 cells, 95 %). With 0.2 m cells the
  threshold is ~0.4 m.
- ``pc_dim_xy`` 21 -> 120: 24 m of pose-cell space, ~25 m of flight at the 95 % gain, so the
  grid does not wrap inside the warehouse (with 0.25 m x 41 cells, an ~11 m ring, seq2 had 3
  false closures between places a ring apart). The active-cell update keeps this at ~0.08 ms.
- ``pc_vt_inject_energy`` 0.15 -> 0 (view-cell relocalisation off). The warehouse's aliased views
  come in consistent sequences (a rack run seen again one pitch further on, parallel aisles flown
  in opposite directions), which is exactly what relocalisation by injection trusts: the injected
  packets win and the pose-cell gate then passes the alias. seq1 (0.25 m cells, with the recency
  guard): 0.15 -> 44-58 false closures, MAE_L 8.5 m; 0.05 -> 0 false, MAE_L 0.30 m; 0.005 -> 0
  false, 0.20 m; 0 -> 0 false, 0.14 m. seq2: 0.02 -> 84 false, MAE_L 9.3 m. The odometry drifts
  less than the gate between revisits, so path integration alone keeps the packet where the map
  needs it. (The injection code is unchanged: set a positive energy to use it.)
- ``exp_recent_guard_s`` (not in OpenRatSLAM) 10 s. Consecutive 10 Hz codes are nearly identical
  (cosine > 0.6 for 87-89 % of neighbours, 22 % five updates apart), so the view often switches
  back to a template created a moment ago, and OpenRatSLAM then links to (or jumps back to) its
  experience, just behind the robot: seq1 (0.25 m cells, no injection) made 54 such re-uses
  within 10 s, on average 0.24 m behind, each shortening the map: MAE_L 1.12 m against 0.19 m
  odometry; with the guard 0.14 m (the same for guards of 3-30 s). 10 s is the evaluation's
  minimum time between a place and its revisit.

Not changed (yet), with the measurement: ``exp_gate_from_odometry`` (off). The fixed 2-cell gate
(0.4 m) is one reason RatSLAM closes nothing outside the warehouse: at true revisits (< 0.5 m,
same heading, > 10 s apart) the odometry has drifted 5.9 m (median, garage loop seed 0) while the
gate takes 0.4 m. Widening the gate by the EKF's covariance since the candidate experience
(chi-square 3 dof, 0.99) once closed loops there (tuning flights, 150 s, fusion, MAE_L /
odometry MAE_L: garage loop seed 0 1.00 -> 0.65, hall figure-eight seed 0 1.00 -> 0.54) and made
seq1 worse (MAE_L 0.35 -> 0.72 m: it links more experiences of one template up to 0.6 m apart).
At the current code it no longer closes them: ``benchmarks/generalization.py --quick --set
tuning --backend ratslam`` with it on gives office / hall / garage 1.00 (unchanged) and the
warehouse 0.549 -> 0.633.
The place codes themselves do not tell a revisit in the garage: true-pair cosine median 0.13,
99th percentile of pairs > 1 m apart 0.45 (a data-derived view threshold cannot help there).

Per-dataset overrides in OpenRatSLAM's shipped configs, for reference: config_stlucia.txt.in sets
``pc_dim_xy=30, pc_cell_x_size=2, exp_delta_pc_threshold=1.0, exp_loops=20, pc_vt_restore=0.04,
vt_shift_match=5, vt_match_threshold=0.085``; config_irataus.txt sets ``pc_dim_xy=11,
pc_cell_x_size=0.015, exp_delta_pc_threshold=2, exp_loops=20, pc_vt_inject_energy=0.1``;
config_oxford_newcollege.txt sets ``pc_dim_xy=30, exp_loops=100, pc_vt_inject_energy=0.2``.
"""

from __future__ import annotations

from dataclasses import dataclass

from fusion_slam.config._base import ConfigError


@dataclass(frozen=True)
class RatSlamConfig:
    """Local view cells, pose-cell network and experience map (OpenRatSLAM names in comments).

    Pose-cell distances (``exp_delta_pc_threshold``) are in cells; ``pc_cell_x_size_m`` is the
    metric size of one x/y cell; one theta cell is ``360 / pc_dim_th`` degrees.
    """

    # pose-cell network (posecell_network.cpp)
    pc_dim_xy: int = 120  # PC_DIM_XY (OpenRatSLAM: 21)
    pc_dim_th: int = 36  # PC_DIM_TH
    pc_w_e_dim: int = 7  # PC_W_E_DIM (excitatory kernel side, cells)
    pc_w_i_dim: int = 5  # PC_W_I_DIM (inhibitory kernel side, cells)
    pc_w_e_var: float = 1.0  # PC_W_E_VAR (used as the Gaussian's sigma, cells)
    pc_w_i_var: float = 2.0  # PC_W_I_VAR
    pc_global_inhib: float = 0.00002  # PC_GLOBAL_INHIB
    pc_cell_x_size_m: float = 0.2  # PC_CELL_X_SIZE, metres per x/y cell (OpenRatSLAM: 1)
    pc_cells_to_avg: int = 3  # PC_CELLS_TO_AVG (hard-coded): find_best averages max +- this
    vt_active_decay: float = 1.0  # VT_ACTIVE_DECAY
    pc_vt_inject_energy: float = 0.0  # PC_VT_INJECT_ENERGY (OpenRatSLAM: 0.15)
    pc_vt_restore: float = 0.05  # PC_VT_RESTORE
    pc_vt_recent_guard: int = 10  # hard-coded: no injection from the 10 newest templates
    exp_delta_pc_threshold: float = 2.0  # EXP_DELTA_PC_THRESHOLD (cells)
    # not in OpenRatSLAM (there: 0, off): experiences younger than this are never link targets
    exp_recent_guard_s: float = 10.0
    # not in OpenRatSLAM: widen the pose-cell gate by the odometry's own uncertainty between the
    # candidate experience and now (Mahalanobis, chi-square 3 dof at this probability), the ring
    # unwrapped by the odometry; with no uncertainty the gate is exactly exp_delta_pc_threshold.
    # Off by default: it closes loops in the new worlds but makes seq1 worse (module docstring)
    exp_gate_from_odometry: bool = False
    exp_gate_probability: float = 0.99
    # experience map (experience_map.cpp)
    exp_correction: float = 0.5  # EXP_CORRECTION
    exp_loops: int = 10  # EXP_LOOPS (relaxation sweeps after every map action)
    # local view cells
    vt_match_threshold: float = 0.6  # cosine similarity threshold for place codes (paper's theta)
    vt_profile_threshold: float = 0.03  # VT_MATCH_THRESHOLD, mean abs. difference of profiles
    vt_shift_match: int = 4  # VT_SHIFT_MATCH (columns)
    vt_step_match: int = 1  # VT_STEP_MATCH (columns)
    template_x_size: int = 60  # TEMPLATE_X_SIZE (intensity-profile columns)
    template_y_size: int = 20  # TEMPLATE_Y_SIZE (intensity-profile rows)
    # finish(): relaxation until the largest position change per sweep is below tolerance
    relax_tolerance_m: float = 1e-4
    relax_max_sweeps: int = 2000

    def __post_init__(self) -> None:
        for name in (
            "pc_dim_xy",
            "pc_dim_th",
            "pc_w_e_dim",
            "pc_w_i_dim",
            "exp_loops",
            "vt_step_match",
            "template_x_size",
            "template_y_size",
            "relax_max_sweeps",
        ):
            _require(getattr(self, name) > 0, name, "must be > 0", getattr(self, name))
        for name in ("pc_cells_to_avg", "vt_shift_match", "pc_vt_recent_guard"):
            _require(getattr(self, name) >= 0, name, "must be >= 0", getattr(self, name))
        for name in (
            "pc_w_e_var",
            "pc_w_i_var",
            "pc_cell_x_size_m",
            "exp_delta_pc_threshold",
            "vt_profile_threshold",
            "relax_tolerance_m",
        ):
            _require(getattr(self, name) > 0, name, "must be > 0", getattr(self, name))
        for name in (
            "pc_global_inhib",
            "pc_vt_inject_energy",
            "pc_vt_restore",
            "vt_active_decay",
            "exp_recent_guard_s",
        ):
            _require(getattr(self, name) >= 0, name, "must be >= 0", getattr(self, name))
        for name in ("pc_w_e_dim", "pc_w_i_dim"):
            value = getattr(self, name)
            _require(value % 2 == 1, name, "must be odd (a centred kernel)", value)
            _require(
                value <= min(self.pc_dim_xy, self.pc_dim_th),
                name,
                f"must not exceed the grid (pc_dim_xy={self.pc_dim_xy}, pc_dim_th={self.pc_dim_th})",
                value,
            )
        _require(
            2 * self.pc_cells_to_avg + 1 <= min(self.pc_dim_xy, self.pc_dim_th),
            "pc_cells_to_avg",
            "must leave 2 * pc_cells_to_avg + 1 <= the grid size",
            self.pc_cells_to_avg,
        )
        _require(
            0.0 < self.exp_gate_probability < 1.0,
            "exp_gate_probability",
            "must be in (0, 1)",
            self.exp_gate_probability,
        )
        _require(
            0.0 < self.exp_correction <= 1.0,
            "exp_correction",
            "must be in (0, 1]",
            self.exp_correction,
        )
        _require(
            -1.0 <= self.vt_match_threshold <= 1.0,
            "vt_match_threshold",
            "must be a cosine in [-1, 1]",
            self.vt_match_threshold,
        )
        _require(
            2 * self.vt_shift_match < self.template_x_size,
            "vt_shift_match",
            f"must leave columns to compare (2 * shift < template_x_size={self.template_x_size})",
            self.vt_shift_match,
        )


def openratslam_defaults(**overrides: object) -> RatSlamConfig:
    """OpenRatSLAM's own values (its code fallbacks, see the module docstring), with overrides."""
    values: dict[str, object] = {
        "pc_dim_xy": 21,
        "pc_cell_x_size_m": 1.0,
        "pc_vt_inject_energy": 0.15,
        "exp_recent_guard_s": 0.0,
    }
    values.update(overrides)
    return RatSlamConfig(**values)  # type: ignore[arg-type]


def _require(ok: bool, name: str, what: str, value: object) -> None:
    if not ok:
        raise ConfigError(f"ratslam.{name} {what}, got {value}")
