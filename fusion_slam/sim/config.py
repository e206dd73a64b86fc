"""Typed simulator configuration (one small frozen section per sensor or subsystem) and presets.

Units are SI unless a name says otherwise (``_deg``, ``_us``, ``_hz``). Every section validates
itself; a bad value raises :class:`SimConfigError` naming the parameter, e.g. ``sim.duration_s``.
``preset_config("seq1" | "seq2" | "seq3")`` gives the three warehouse flights of the paper.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

from fusion_slam.config import ConfigError, from_dict, to_dict
from fusion_slam.config._base import require_non_negative, require_positive

PRESETS = ("seq1", "seq2", "seq3")
# flight patterns over the lane grid of any world (sim/patterns.py)
PATTERNS = ("loop", "tour", "lawnmower", "figure-eight", "random-walk")
ROUTES = ("seq1", "seq2", "seq3", "file", *PATTERNS)
# worlds by name (sim/worlds/): "room" is the room built around a trajectory file
WORLDS = ("warehouse", "office", "hall", "garage", "room")
GYRO_MODELS = ("legacy", "mems")
FILE_YAW_MODES = ("auto", "travel", "x", "z")


class SimConfigError(ConfigError):
    """A simulator setting is invalid (the message names the parameter)."""


# the config's validators, raising the simulator's error
_positive = partial(require_positive, error=SimConfigError)
_non_negative = partial(require_non_negative, error=SimConfigError)


@dataclass(frozen=True)
class OfficeConfig:
    """Office floor (sim/worlds/office.py): ``blocks`` (nx, ny) blocks of rooms between corridors
    ``corridor_m`` wide (also along the outer walls); each block is split into two rooms by a
    wall, each room has a door ``door_m`` wide onto a corridor and a desk; a room's corridor
    faces are glass with probability ``glass_fraction``. Glass: the camera sees through it (the
    renderer leaves glass out), the radar sees it weakly (low reflectivity, see-through with the
    rack through-loss), as 77 GHz radar does with float glass."""

    blocks: tuple[int, int] = (3, 2)
    block_m: tuple[float, float] = (6.0, 6.0)
    corridor_m: float = 2.4
    height_m: float = 3.0  # floor to ceiling
    door_m: float = 1.0
    glass_fraction: float = 0.3

    def __post_init__(self) -> None:
        if len(self.blocks) != 2 or min(self.blocks) < 1 or len(self.block_m) != 2:
            raise SimConfigError("world.office.blocks / block_m must be two positive values")
        _positive(
            "world.office",
            block_x=self.block_m[0],
            block_y=self.block_m[1],
            corridor_m=self.corridor_m,
            height_m=self.height_m,
            door_m=self.door_m,
        )
        if self.corridor_m < 2.0:
            raise SimConfigError("world.office.corridor_m must be >= 2 (0.6 m clearance + sway)")
        if not 0.0 <= self.glass_fraction <= 1.0:
            raise SimConfigError("world.office.glass_fraction must be in [0, 1]")


@dataclass(frozen=True)
class HallConfig:
    """Open hall (sim/worlds/hall.py): ``size_m``, a lane grid every ``lane_spacing_m`` that the
    flights follow, sparse pillars every ``pillar_spacing`` lane cells and ``pallets`` pallet
    stacks placed at random in the cells, clear of the lanes by ``lane_clearance_m``."""

    size_m: tuple[float, float] = (30.0, 20.0)
    height_m: float = 8.0
    lane_spacing_m: float = 4.0
    pillar_spacing: int = 2
    pillar_size_m: float = 0.5
    pallets: int = 14
    lane_clearance_m: float = 1.0

    def __post_init__(self) -> None:
        if len(self.size_m) != 2:
            raise SimConfigError("world.hall.size_m must be (width, depth)")
        _positive(
            "world.hall",
            size_x=self.size_m[0],
            size_y=self.size_m[1],
            height_m=self.height_m,
            lane_spacing_m=self.lane_spacing_m,
            pillar_spacing=self.pillar_spacing,
            pillar_size_m=self.pillar_size_m,
            lane_clearance_m=self.lane_clearance_m,
        )
        _non_negative("world.hall", pallets=self.pallets)
        if min(self.size_m) < 3 * self.lane_spacing_m:
            raise SimConfigError("world.hall.size_m must hold at least 3 lanes each way")


@dataclass(frozen=True)
class GarageConfig:
    """Parking garage (sim/worlds/garage.py): a regular grid of pillars ``pillar_spacing_m``
    apart (``cells`` (nx, ny) of them; strong aliasing), driving lanes half-way between the
    pillar lines, a low ceiling, and cars parked on both sides of each pillar with probability
    ``occupancy``."""

    cells: tuple[int, int] = (4, 3)
    pillar_spacing_m: float = 8.0
    pillar_size_m: float = 0.6
    height_m: float = 2.7
    occupancy: float = 0.7

    def __post_init__(self) -> None:
        if len(self.cells) != 2 or min(self.cells) < 2:
            raise SimConfigError("world.garage.cells must be two counts >= 2")
        _positive(
            "world.garage",
            pillar_spacing_m=self.pillar_spacing_m,
            pillar_size_m=self.pillar_size_m,
            height_m=self.height_m,
        )
        if self.pillar_spacing_m < 7.0:
            raise SimConfigError("world.garage.pillar_spacing_m must be >= 7 (cars and lanes)")
        if not 0.0 <= self.occupancy <= 1.0:
            raise SimConfigError("world.garage.occupancy must be in [0, 1]")


@dataclass(frozen=True)
class WorldConfig:
    """Warehouse floor plan (world frame: origin at the south-west corner, x east, y north).

    Racks run east-west in ``n_rack_rows`` rows and ``rack_blocks`` blocks separated by
    north-south cross-aisles; aisles run between the rows. ``racks_m`` (x0, y0, x1, y1) and
    ``pillars_m`` (x, y) override the generated racks / free-standing pillars when not empty.
    ``kind="room"`` (used with a trajectory file) builds a room around the path instead;
    ``"office"``, ``"hall"`` and ``"garage"`` build those worlds from their sections.
    """

    kind: str = "warehouse"
    size_m: tuple[float, float] = (24.0, 16.0)
    wall_height_m: float = 6.0
    n_rack_rows: int = 4
    rack_blocks: int = 2
    rack_depth_m: float = 1.0
    rack_height_m: float = 3.2
    aisle_width_m: float = 2.5
    end_aisle_m: float = 2.5  # cross-aisle between the west/east walls and the racks
    center_aisle_m: float = 3.0  # cross-aisle between two blocks
    bay_width_m: float = 2.7  # rack bays: one box texture per bay
    n_bay_designs: int = 5  # distinct bay textures (few => strong visual aliasing)
    texture_variation: float = 0.06  # per-bay brightness jitter (relative sigma)
    pillar_size_m: float = 0.4
    pilaster_spacing_m: float = 6.0  # wall pillars (0 = none)
    racks_m: tuple = ()
    pillars_m: tuple = ()
    room_margin_m: float = 3.0  # room world: wall distance from the path's bounding box
    room_obstacles: int = 6  # room world: pillars / box stacks placed clear of the path
    room_clearance_m: float = 1.0  # room world: obstacle distance from the path
    office: OfficeConfig = field(default_factory=OfficeConfig)
    hall: HallConfig = field(default_factory=HallConfig)
    garage: GarageConfig = field(default_factory=GarageConfig)

    def __post_init__(self) -> None:
        if self.kind not in WORLDS:
            raise SimConfigError(
                f"world.kind must be one of {', '.join(WORLDS)}, got '{self.kind}'"
            )
        if len(self.size_m) != 2:
            raise SimConfigError("world.size_m must be (width, depth)")
        _positive(
            "world",
            size_x=self.size_m[0],
            size_y=self.size_m[1],
            wall_height_m=self.wall_height_m,
            n_rack_rows=self.n_rack_rows,
            rack_blocks=self.rack_blocks,
            rack_depth_m=self.rack_depth_m,
            rack_height_m=self.rack_height_m,
            aisle_width_m=self.aisle_width_m,
            end_aisle_m=self.end_aisle_m,
            center_aisle_m=self.center_aisle_m,
            bay_width_m=self.bay_width_m,
            n_bay_designs=self.n_bay_designs,
            pillar_size_m=self.pillar_size_m,
            room_margin_m=self.room_margin_m,
            room_clearance_m=self.room_clearance_m,
        )
        _non_negative(
            "world",
            texture_variation=self.texture_variation,
            pilaster_spacing_m=self.pilaster_spacing_m,
            room_obstacles=self.room_obstacles,
        )
        free_y = self.size_m[1] - self.n_rack_rows * self.rack_depth_m
        free_y -= (self.n_rack_rows - 1) * self.aisle_width_m
        if free_y < 2.0 * 1.4:
            raise SimConfigError(
                "world.size_m: the rack rows and aisles leave no room for the outer aisles"
            )
        free_x = self.size_m[0] - 2 * self.end_aisle_m
        free_x -= (self.rack_blocks - 1) * self.center_aisle_m
        if free_x / self.rack_blocks < 2.0:
            raise SimConfigError("world.size_m: racks would be shorter than 2 m")


@dataclass(frozen=True)
class TrajectoryConfig:
    """Flight path: a route through the aisles (or a file), speed profile, sway, altitude, and
    the quadrotor attitude (roll / pitch from acceleration, drag, gusts, trim; see
    :func:`fusion_slam.sim.trajectory.with_attitude`). :meth:`level` turns the attitude and the
    altitude wander off."""

    # "seq1" loop, "seq2" aisle tour, "seq3" both (warehouse presets), "file", or a pattern
    # over the world's lane grid (PATTERNS, sim/patterns.py)
    route: str = "seq1"
    laps: int = 2  # seq1, loop, figure-eight: times around
    walk_steps: int = 24  # random-walk: lane-grid edges walked before returning to the start
    speed_min_m_s: float = 0.5  # cruise speed varies smoothly in [min, max]
    speed_max_m_s: float = 1.1
    min_turn_speed_m_s: float = 0.5
    max_lateral_accel_m_s2: float = 0.5
    max_yaw_rate_rad_s: float = 0.9
    max_accel_m_s2: float = 0.4
    corner_smoothing_m: float = 0.6  # Gaussian smoothing of the route polyline (arc length)
    sway_amplitude_m: float = 0.06  # lateral sway (sum of slow sines + filtered noise)
    yaw_jitter_deg: float = 1.5
    altitude_m: float = 1.4
    altitude_sway_m: float = 0.05
    # slow altitude changes (the altitude hold wanders, the pilot climbs and descends): std and
    # correlation time, softly limited to 2.5 std
    altitude_wander_m: float = 0.15
    altitude_wander_s: float = 5.0
    # Attitude (a quadrotor tilts its thrust to accelerate): roll and pitch follow the thrust
    # direction a + drag + g (attitude loop lag ``tilt_lag_s``), plus gusts (downwash off racks,
    # HVAC) and a constant hover trim (thrust axis vs IMU misalignment), both per axis std.
    tilt_from_acceleration: bool = True
    rotor_drag_1_s: float = 0.3  # linear rotor drag / mass: cruise pitch atan(k v / g)
    tilt_lag_s: float = 0.1
    gust_tilt_deg: float = 1.0
    gust_correlation_s: float = 0.5
    trim_tilt_deg: float = 0.7
    hover_s: float = 1.5  # hovering at start and end
    # at rest before the flight (s): on its landing gear or held still, as the real TI bag
    # starts -- no sway, jitter or gusts, so the gyro reads its bias (the MEMS worlds: 2 s)
    rest_s: float = 0.0
    sample_rate_hz: float = 100.0  # spline knots
    file_yaw: str = "auto"  # "auto" (from the file's orientation), "travel", "x", "z" axis
    file_min_extent_m: float = 6.0  # smaller file paths are scaled up to this extent
    file_max_speed_m_s: float = 1.5  # then slowed down so the 95th speed percentile is this
    file_smoothing_s: float = 0.25  # Gaussian smoothing of the file path (hand tremor)

    def __post_init__(self) -> None:
        if self.route not in ROUTES:
            raise SimConfigError(f"trajectory.route must be one of {ROUTES}, got '{self.route}'")
        if self.file_yaw not in FILE_YAW_MODES:
            raise SimConfigError(
                f"trajectory.file_yaw must be one of {FILE_YAW_MODES}, got '{self.file_yaw}'"
            )
        _positive(
            "trajectory",
            laps=self.laps,
            walk_steps=self.walk_steps,
            speed_min_m_s=self.speed_min_m_s,
            min_turn_speed_m_s=self.min_turn_speed_m_s,
            max_lateral_accel_m_s2=self.max_lateral_accel_m_s2,
            max_yaw_rate_rad_s=self.max_yaw_rate_rad_s,
            max_accel_m_s2=self.max_accel_m_s2,
            corner_smoothing_m=self.corner_smoothing_m,
            altitude_m=self.altitude_m,
            sample_rate_hz=self.sample_rate_hz,
            file_min_extent_m=self.file_min_extent_m,
            file_max_speed_m_s=self.file_max_speed_m_s,
        )
        _non_negative(
            "trajectory",
            sway_amplitude_m=self.sway_amplitude_m,
            yaw_jitter_deg=self.yaw_jitter_deg,
            altitude_sway_m=self.altitude_sway_m,
            altitude_wander_m=self.altitude_wander_m,
            hover_s=self.hover_s,
            rest_s=self.rest_s,
            file_smoothing_s=self.file_smoothing_s,
            rotor_drag_1_s=self.rotor_drag_1_s,
            tilt_lag_s=self.tilt_lag_s,
            gust_tilt_deg=self.gust_tilt_deg,
            trim_tilt_deg=self.trim_tilt_deg,
        )
        _positive(
            "trajectory",
            altitude_wander_s=self.altitude_wander_s,
            gust_correlation_s=self.gust_correlation_s,
        )
        if self.speed_max_m_s < self.speed_min_m_s:
            raise SimConfigError("trajectory.speed_max_m_s must be >= trajectory.speed_min_m_s")

    def level(self) -> TrajectoryConfig:
        """The same flight with the body held level (roll = pitch = 0: no tilt, gusts or trim)
        and no slow altitude changes, as the simulator flew before the attitude model."""
        return replace(
            self,
            tilt_from_acceleration=False,
            gust_tilt_deg=0.0,
            trim_tilt_deg=0.0,
            altitude_wander_m=0.0,
        )


@dataclass(frozen=True)
class LightingConfig:
    """Ceiling lights in a grid of zones, a dim ambient level, and an on/off schedule.

    Illuminance is relative (1 ~ right under a lit zone). ``schedule`` overrides the random
    schedule: entries (t_s, zone, on) with zone -1 meaning every zone.
    """

    zones: tuple[int, int] = (3, 2)
    light_height_m: float = 5.6
    power: float = 1.0
    falloff_m: float = 7.0
    indirect: float = 0.35  # fraction of a light that reaches a surface regardless of its normal
    ambient: float = 0.01  # daylight / emergency light, always on
    switching: bool = False  # random switching (seq3)
    mean_switch_interval_s: float = 18.0
    min_switch_gap_s: float = 5.0
    global_switch_prob: float = 0.5
    ramp_on_s: float = 0.12
    ramp_off_s: float = 0.03
    schedule: tuple = ()

    def __post_init__(self) -> None:
        if len(self.zones) != 2 or min(self.zones) < 1:
            raise SimConfigError("lighting.zones must be two positive counts (nx, ny)")
        _positive(
            "lighting",
            light_height_m=self.light_height_m,
            power=self.power,
            falloff_m=self.falloff_m,
            mean_switch_interval_s=self.mean_switch_interval_s,
            ramp_on_s=self.ramp_on_s,
            ramp_off_s=self.ramp_off_s,
        )
        _non_negative(
            "lighting",
            indirect=self.indirect,
            ambient=self.ambient,
            min_switch_gap_s=self.min_switch_gap_s,
        )
        if not 0.0 <= self.global_switch_prob <= 1.0:
            raise SimConfigError("lighting.global_switch_prob must be in [0, 1]")
        for entry in self.schedule:
            if len(entry) != 3:
                raise SimConfigError("lighting.schedule entries must be (t_s, zone, on)")


@dataclass(frozen=True)
class CameraConfig:
    """Forward-looking pinhole camera shared by the DVS and the grayscale frames."""

    width: int = 86
    height: int = 65
    hfov_deg: float = 70.0
    position_m: tuple[float, float, float] = (0.10, 0.0, 0.03)  # in the body frame (FLU)
    supersample: int = 2  # rays per pixel column (averaged): anti-aliased silhouettes

    def __post_init__(self) -> None:
        _positive("camera", width=self.width, height=self.height, supersample=self.supersample)
        if not 10.0 < self.hfov_deg < 170.0:
            raise SimConfigError(f"camera.hfov_deg must be in (10, 170), got {self.hfov_deg}")


@dataclass(frozen=True)
class DvsConfig:
    """ESIM / v2e-like event model on the log of the pixel irradiance.

    Contrast thresholds per pixel ~ N(threshold, threshold_sigma); photoreceptor low-pass with a
    cut-off proportional to the irradiance (slower in the dark); refractory period; leak events
    (reference drift) and shot-noise events whose rate rises in the dark; a few hot pixels.
    """

    render_rate_hz: float = 1000.0
    threshold: float = 0.25
    threshold_sigma: float = 0.03
    threshold_min: float = 0.08
    refractory_us: float = 500.0
    dark_irradiance: float = 0.0015  # log(I + dark): contrast compresses in the dark
    cutoff_hz: float = 250.0  # photoreceptor bandwidth under full light
    cutoff_min_hz: float = 8.0
    cutoff_ref_irradiance: float = 0.25  # cut-off scales with irradiance / this
    leak_rate_hz: float = 0.1
    shot_noise_rate_hz: float = 0.05  # per pixel, bright scene
    shot_noise_dark_rate_hz: float = 2.0  # per pixel, at zero irradiance
    hot_pixel_fraction: float = 0.0005
    hot_pixel_rate_hz: float = 15.0
    noise_window_s: float = 0.05

    def __post_init__(self) -> None:
        _positive(
            "dvs",
            render_rate_hz=self.render_rate_hz,
            threshold=self.threshold,
            threshold_min=self.threshold_min,
            dark_irradiance=self.dark_irradiance,
            cutoff_hz=self.cutoff_hz,
            cutoff_min_hz=self.cutoff_min_hz,
            cutoff_ref_irradiance=self.cutoff_ref_irradiance,
            noise_window_s=self.noise_window_s,
        )
        _non_negative(
            "dvs",
            threshold_sigma=self.threshold_sigma,
            refractory_us=self.refractory_us,
            leak_rate_hz=self.leak_rate_hz,
            shot_noise_rate_hz=self.shot_noise_rate_hz,
            shot_noise_dark_rate_hz=self.shot_noise_dark_rate_hz,
            hot_pixel_fraction=self.hot_pixel_fraction,
            hot_pixel_rate_hz=self.hot_pixel_rate_hz,
        )
        if self.render_rate_hz < 100.0:
            raise SimConfigError("dvs.render_rate_hz must be >= 100")


@dataclass(frozen=True)
class FrameConfig:
    """Grayscale (APS) frames: auto-exposure with lag, shot / read / fixed-pattern noise."""

    enabled: bool = True
    rate_hz: float = 25.0
    ae_target: float = 0.45  # mean output level the auto-exposure aims at (0..1)
    ae_speed: float = 0.12  # fraction of the log-exposure error corrected per frame (lag)
    exposure_min_ms: float = 0.05
    exposure_max_ms: float = 30.0
    gain_max: float = 8.0
    full_scale_ms: float = 4.0  # exposure that brings irradiance 1.0 to full scale at gain 1
    full_well_e: float = 2500.0  # small pixels
    read_noise_e: float = 6.0
    dsnu_e: float = 4.0  # dark-signal non-uniformity (fixed pattern, electrons)
    prnu: float = 0.01  # photo-response non-uniformity (relative)
    max_subframes: int = 6  # renders averaged over the exposure (motion blur)

    def __post_init__(self) -> None:
        _positive(
            "frames",
            rate_hz=self.rate_hz,
            ae_target=self.ae_target,
            ae_speed=self.ae_speed,
            exposure_min_ms=self.exposure_min_ms,
            exposure_max_ms=self.exposure_max_ms,
            gain_max=self.gain_max,
            full_scale_ms=self.full_scale_ms,
            full_well_e=self.full_well_e,
            max_subframes=self.max_subframes,
        )
        _non_negative("frames", read_noise_e=self.read_noise_e, dsnu_e=self.dsnu_e, prnu=self.prnu)
        if self.exposure_max_ms < self.exposure_min_ms:
            raise SimConfigError("frames.exposure_max_ms must be >= frames.exposure_min_ms")
        if self.exposure_max_ms * 1e-3 > 1.0 / self.rate_hz:
            raise SimConfigError("frames.exposure_max_ms must not exceed the frame period")


@dataclass(frozen=True)
class RadarConfig:
    """TI-like FMCW radar: azimuth bins cast into the world, SNR-driven detection, noise.

    SNR (dB) = snr_ref_db + reflectivity + incidence + antenna pattern - 10 n log10(r / 1 m)
    + Swerling-1 fading + a per-scan offset, with n = 4 for point scatterers and
    ``surface_range_exponent`` for surfaces. A return is detected when SNR >
    detection_threshold_db and reported with intensity = SNR. Doppler positive = receding, then
    quantised to ``doppler_step_m_s``. The radar tilts with the body (roll / pitch of the
    trajectory); systematic errors the metadata does not know: a mounting yaw error and a clock
    offset to the IMU (both of random sign). People walking the aisles give returns with their
    own Doppler. Defaults are calibrated on the TI bag in ../shared/data (see
    benchmarks/sim_realism.py).
    """

    rate_hz: float = 20.0
    fov_az_deg: float = 60.0
    fov_el_deg: float = 40.0
    range_min_m: float = 0.2
    range_max_m: float = 10.0
    n_az_bins: int = 64
    position_m: tuple[float, float, float] = (0.08, 0.0, -0.03)  # lever arm in the body (FLU)
    snr_ref_db: float = 32.0
    detection_threshold_db: float = 6.0
    antenna_loss_db: float = 10.0  # two-way loss at the edge of the azimuth / elevation FOV
    scan_snr_sigma_db: float = 2.0  # per-scan SNR offset (attitude, CFAR noise floor)
    incidence_exponent: float = 1.5  # backscatter ~ cos(incidence)^(2 * exponent)
    scatterer_snr_db: float = 8.0  # extra SNR of point scatterers (uprights, corners)
    surface_range_exponent: float = 3.0  # extended surfaces fill the range cell: r^-3
    rack_through_loss_db: float = 3.0  # one-way loss through a rack face (cardboard)
    floor_returns: float = 4.0  # mean candidate floor returns per scan
    floor_snr_db: float = -8.0
    range_sigma_m: float = 0.05
    az_sigma_center_deg: float = 1.0
    az_sigma_edge_deg: float = 3.0
    el_sigma_deg: float = 1.5
    doppler_sigma_m_s: float = 0.04
    doppler_step_m_s: float = 0.125
    clutter_rate: float = 1.4  # Poisson mean per scan, random position and Doppler
    clutter_doppler_m_s: float = 2.0  # clutter Doppler uniform in +-this
    ghost_rate: float = 1.0  # multipath ghosts (mirror images behind walls) per scan
    timing_jitter_ms: float = 1.0  # the scan happens this far (std) from its timestamp
    # Radar clock vs IMU clock: every scan happens this much later or earlier (random sign)
    # than its timestamp says (trigger / driver latency left after timestamping).
    time_offset_ms: float = 4.0
    # Non-static scatterers: people walking the aisles (forklifts, pickers), each a few
    # detections per scan with its own velocity plus limb micro-Doppler. Radar only: the camera
    # renders the static warehouse.
    movers: int = 4
    mover_speed_m_s: float = 1.0  # mean walking speed (each mover: 0.6-1.4 x this)
    mover_points: float = 3.0  # mean candidate returns per mover in view
    mover_snr_db: float = 4.0  # extra SNR of a mover's return (like scatterer_snr_db)
    mover_micro_doppler_m_s: float = 0.3  # std of the limb / body Doppler spread
    # Mounting error: the radar is physically turned by this much about z (random sign), while
    # the sequence metadata keeps the nominal extrinsic, as a calibration good to a degree would.
    mount_yaw_error_deg: float = 1.0
    # Environment returns (the newer worlds; off for the warehouse presets, whose output stays
    # that of the model above): the floor and the ceiling seen inside the elevation beam
    # (concrete joints, cables, lamps, ducts, sprinklers: Poisson candidates spread over the
    # visible floor / ceiling, each a static point), static clutter points (furniture,
    # fixtures) anywhere in the visible free space, and floor-bounce multipath (a return
    # mirrored in the floor, its image-method geometry and Doppler). Calibrated so that the
    # detections per scan at 1-2 m altitude fall inside the TI bag's range (median 19-87;
    # benchmarks/sim_realism.py).
    environment_returns: bool = False
    env_floor_returns: float = 40.0  # mean candidates per scan
    env_floor_snr_db: float = 0.0
    env_ceiling_returns: float = 25.0
    env_ceiling_snr_db: float = 2.0
    env_static_clutter: float = 8.0  # mean static clutter candidates per scan
    env_static_clutter_snr_db: float = 4.0
    env_multipath_prob: float = 0.2  # chance that a return also comes back via the floor
    env_multipath_loss_db: float = 6.0

    def __post_init__(self) -> None:
        _non_negative(
            "radar",
            env_floor_returns=self.env_floor_returns,
            env_ceiling_returns=self.env_ceiling_returns,
            env_static_clutter=self.env_static_clutter,
            env_multipath_loss_db=self.env_multipath_loss_db,
        )
        if not 0.0 <= self.env_multipath_prob <= 1.0:
            raise SimConfigError("radar.env_multipath_prob must be in [0, 1]")
        _positive(
            "radar",
            rate_hz=self.rate_hz,
            fov_az_deg=self.fov_az_deg,
            fov_el_deg=self.fov_el_deg,
            range_min_m=self.range_min_m,
            n_az_bins=self.n_az_bins,
        )
        _non_negative(
            "radar",
            antenna_loss_db=self.antenna_loss_db,
            scan_snr_sigma_db=self.scan_snr_sigma_db,
            rack_through_loss_db=self.rack_through_loss_db,
            incidence_exponent=self.incidence_exponent,
            floor_returns=self.floor_returns,
            range_sigma_m=self.range_sigma_m,
            az_sigma_center_deg=self.az_sigma_center_deg,
            az_sigma_edge_deg=self.az_sigma_edge_deg,
            el_sigma_deg=self.el_sigma_deg,
            doppler_sigma_m_s=self.doppler_sigma_m_s,
            doppler_step_m_s=self.doppler_step_m_s,
            clutter_rate=self.clutter_rate,
            clutter_doppler_m_s=self.clutter_doppler_m_s,
            ghost_rate=self.ghost_rate,
            timing_jitter_ms=self.timing_jitter_ms,
            mount_yaw_error_deg=self.mount_yaw_error_deg,
            time_offset_ms=self.time_offset_ms,
            movers=self.movers,
            mover_speed_m_s=self.mover_speed_m_s,
            mover_points=self.mover_points,
            mover_micro_doppler_m_s=self.mover_micro_doppler_m_s,
        )
        if self.range_max_m <= self.range_min_m:
            raise SimConfigError("radar.range_max_m must be > radar.range_min_m")
        if self.fov_az_deg > 90.0:
            raise SimConfigError("radar.fov_az_deg must be <= 90")

    def noise_free(self) -> RadarConfig:
        """The same radar without noise, clutter, ghosts, moving targets, timing jitter or
        offset, mounting error or quantisation (the fading that decides detection stays)."""
        return replace(
            self,
            time_offset_ms=0.0,
            movers=0,
            range_sigma_m=0.0,
            az_sigma_center_deg=0.0,
            az_sigma_edge_deg=0.0,
            el_sigma_deg=0.0,
            doppler_sigma_m_s=0.0,
            doppler_step_m_s=0.0,
            clutter_rate=0.0,
            ghost_rate=0.0,
            env_static_clutter=0.0,
            env_multipath_prob=0.0,
            timing_jitter_ms=0.0,
            mount_yaw_error_deg=0.0,
        )


@dataclass(frozen=True)
class MemsGyroConfig:
    """MEMS gyro bias model (``ImuConfig.gyro_model = "mems"``, sim/imu.py ``MemsGyroBias``):
    per axis, bias(t) = turn-on bias + random walk + TCO x (T(t) - T(0)) + Gauss-Markov bias
    instability, with the board temperature T(t) warming up by ``warmup_delta_k`` after
    power-on (time constant ``warmup_tau_s``; the sequence starts ``power_on_s`` after it) plus
    a slow ambient wander (``ambient_temp_k`` std, ``ambient_tau_s``).

    Datasheet figures the defaults come from (1 deg/s = 0.01745 rad/s):

    - Bosch BMI088 (BST-BMI088-DS001): zero-rate offset +-1 deg/s; zero-rate offset change over
      temperature +-0.015 deg/s/K; output noise density 0.014 deg/s/sqrt(Hz); bias stability
      ~2 deg/h; sensitivity tolerance +-1 %.
    - TDK ICM-20948 (DS-000189): initial zero-rate offset tolerance +-5 deg/s; ZRO variation over
      temperature +-0.05 deg/s/K; rate noise spectral density 0.015 deg/s/sqrt(Hz); sensitivity
      tolerance +-1.5 %.

    Chosen: turn-on bias std 1 deg/s per axis (the BMI088's +-1 deg/s typical offset taken as
    one sigma, well inside the ICM-20948's +-5 deg/s: trimmed at the factory, not at boot;
    the radar-gyro EKF starts with no bias estimate, like the real bag's run); TCO std
    0.03 deg/s/K (between 0.015 and 0.05); 12 K of warm-up (motors, ESCs, the board's own
    dissipation) with a 120 s time constant, the sequence starting 20 s after power-on; noise
    density 0.015 deg/s/sqrt(Hz); bias random walk 1e-4 rad/s^2/sqrt(Hz) (0.036 deg/s of bias
    std after 40 s: the rate random walk of consumer MEMS Allan plots, a few times the BMI088's
    bias stability); bias instability 3 deg/h (Gauss-Markov, 100 s); scale error 1 %. These make
    the radar-gyro odometry about as hard as on the real TI bag, whose heading is ~35 deg off
    after 40 s (benchmarks/sim_realism.py reports the simulated figure).
    """

    turn_on_bias_rad_s: float = 0.01745  # 1 deg/s std per axis
    bias_walk: float = 1e-4  # rad/s^2/sqrt(Hz): bias std grows as bias_walk * sqrt(t)
    tco_rad_s_k: float = 5.2e-4  # 0.03 deg/s/K std per axis
    warmup_delta_k: float = 12.0
    warmup_tau_s: float = 120.0
    power_on_s: float = 20.0
    ambient_temp_k: float = 0.5  # std of the slow ambient / airflow temperature wander
    ambient_tau_s: float = 30.0
    instability_rad_s: float = 1.45e-5  # 3 deg/h
    instability_tau_s: float = 100.0
    noise_density: float = 2.6e-4  # rad/s/sqrt(Hz) (0.015 deg/s/sqrt(Hz))
    scale_error: float = 0.01  # relative, random sign per axis

    def __post_init__(self) -> None:
        _non_negative(
            "imu.mems",
            turn_on_bias_rad_s=self.turn_on_bias_rad_s,
            bias_walk=self.bias_walk,
            tco_rad_s_k=self.tco_rad_s_k,
            warmup_delta_k=self.warmup_delta_k,
            power_on_s=self.power_on_s,
            ambient_temp_k=self.ambient_temp_k,
            instability_rad_s=self.instability_rad_s,
            noise_density=self.noise_density,
            scale_error=self.scale_error,
        )
        _positive(
            "imu.mems",
            warmup_tau_s=self.warmup_tau_s,
            ambient_tau_s=self.ambient_tau_s,
            instability_tau_s=self.instability_tau_s,
        )


@dataclass(frozen=True)
class ImuConfig:
    """Body-frame (FLU) gyro and accelerometer: white noise, turn-on bias, bias random walk;
    the gyro also has a Gauss-Markov bias instability, a warm-up (temperature) bias drift and a
    scale-factor error. ``gyro_model="mems"`` replaces the gyro's error terms by the
    datasheet-calibrated :class:`MemsGyroConfig` model (``mems``); ``"legacy"`` (the warehouse
    presets) keeps the terms below."""

    rate_hz: float = 1000.0
    gyro_model: str = "legacy"
    mems: MemsGyroConfig = field(default_factory=MemsGyroConfig)
    gyro_noise_density: float = 1.7e-4  # rad/s/sqrt(Hz)
    gyro_bias_sigma: float = 0.003  # rad/s, constant turn-on bias per axis
    gyro_bias_walk: float = 2e-5  # rad/s^2/sqrt(Hz)
    gyro_scale_error: float = 0.008  # yaw-gyro scale-factor error (MEMS: 0.3-1 %), random sign
    # bias instability: first-order Gauss-Markov, std and correlation time
    gyro_bias_gm_sigma: float = 1e-4  # rad/s (~20 deg/h, consumer MEMS)
    gyro_bias_gm_tau_s: float = 60.0
    # warm-up: the bias moves by N(0, gyro_warmup_drift) per axis as the board heats up after
    # power-on (motors, ESCs: ~10-15 K at ~0.01 deg/s/K), exponentially with gyro_warmup_tau_s;
    # the sequence starts gyro_power_on_s after power-on (boot, arming, take-off)
    gyro_warmup_drift: float = 0.003  # rad/s
    gyro_warmup_tau_s: float = 180.0
    gyro_power_on_s: float = 60.0
    accel_enabled: bool = True
    accel_noise_density: float = 2.0e-3  # m/s^2/sqrt(Hz)
    accel_bias_sigma: float = 0.05  # m/s^2
    accel_bias_walk: float = 1e-4  # m/s^3/sqrt(Hz)
    vibration_m_s2: float = 0.8  # rotor vibration amplitude on the accelerometer
    vibration_hz: float = 165.0

    def __post_init__(self) -> None:
        if self.gyro_model not in GYRO_MODELS:
            raise SimConfigError(
                f"imu.gyro_model must be one of {', '.join(GYRO_MODELS)}, got '{self.gyro_model}'"
            )
        _positive(
            "imu",
            rate_hz=self.rate_hz,
            vibration_hz=self.vibration_hz,
            gyro_bias_gm_tau_s=self.gyro_bias_gm_tau_s,
            gyro_warmup_tau_s=self.gyro_warmup_tau_s,
        )
        _non_negative(
            "imu",
            gyro_bias_gm_sigma=self.gyro_bias_gm_sigma,
            gyro_warmup_drift=self.gyro_warmup_drift,
            gyro_power_on_s=self.gyro_power_on_s,
            gyro_noise_density=self.gyro_noise_density,
            gyro_bias_sigma=self.gyro_bias_sigma,
            gyro_bias_walk=self.gyro_bias_walk,
            gyro_scale_error=self.gyro_scale_error,
            accel_noise_density=self.accel_noise_density,
            accel_bias_sigma=self.accel_bias_sigma,
            accel_bias_walk=self.accel_bias_walk,
            vibration_m_s2=self.vibration_m_s2,
        )

    def noise_free(self) -> ImuConfig:
        """The same IMU without noise, bias, drift, scale error or vibration (for tests)."""
        return replace(
            self,
            gyro_bias_gm_sigma=0.0,
            gyro_warmup_drift=0.0,
            gyro_noise_density=0.0,
            gyro_bias_sigma=0.0,
            gyro_bias_walk=0.0,
            gyro_scale_error=0.0,
            accel_noise_density=0.0,
            accel_bias_sigma=0.0,
            accel_bias_walk=0.0,
            vibration_m_s2=0.0,
            gyro_model="legacy",
        )


@dataclass(frozen=True)
class SimConfig:
    """Everything one simulated sequence needs. ``duration_s=None`` flies the whole route."""

    preset: str = "seq1"
    seed: int = 0
    duration_s: float | None = None
    trajectory_file: str | None = None
    chunk_s: float = 1.0
    ground_truth_rate_hz: float = 100.0
    world: WorldConfig = field(default_factory=WorldConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    lighting: LightingConfig = field(default_factory=LightingConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    dvs: DvsConfig = field(default_factory=DvsConfig)
    frames: FrameConfig = field(default_factory=FrameConfig)
    radar: RadarConfig = field(default_factory=RadarConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.seed, int) or self.seed < 0:
            raise SimConfigError(f"sim.seed must be a non-negative integer, got {self.seed}")
        if self.duration_s is not None and not 0 < self.duration_s < float("inf"):
            raise SimConfigError(f"sim.duration_s must be > 0 and finite, got {self.duration_s}")
        _positive("sim", chunk_s=self.chunk_s, ground_truth_rate_hz=self.ground_truth_rate_hz)
        if self.trajectory_file is not None and self.trajectory.route != "file":
            raise SimConfigError("sim.trajectory_file needs trajectory.route = 'file'")
        if self.trajectory.route == "file":
            if self.trajectory_file is None:
                raise SimConfigError("trajectory.route 'file' needs sim.trajectory_file")
            if not Path(self.trajectory_file).is_file():
                raise SimConfigError(f"sim.trajectory_file not found: {self.trajectory_file}")

    def as_dict(self) -> dict:
        """Plain nested dict (JSON-safe)."""
        return to_dict(self)

    @classmethod
    def from_dict(cls, data: dict) -> SimConfig:
        """Inverse of :meth:`as_dict`; unknown keys are an error naming the key."""
        try:
            return from_dict(cls, data, where="sim")
        except SimConfigError:
            raise
        except ConfigError as exc:
            raise SimConfigError(str(exc)) from None


def preset_config(
    name: str,
    seed: int = 0,
    duration_s: float | None = None,
    trajectory_file: str | Path | None = None,
) -> SimConfig:
    """The configuration of preset ``name`` (seq1 | seq2 | seq3).

    seq1: one loop around the west block of racks, flown twice (~2.5 min). seq2: a tour of every
    aisle with revisits (~4.5 min). seq3: seq1's loop then seq2's tour with the lights switched
    off and on at random times. ``trajectory_file`` replaces the route by that file's path with a
    room generated around it (the preset still chooses the lighting).
    """
    if name not in PRESETS:
        raise SimConfigError(f"preset must be one of {PRESETS}, got '{name}'")
    trajectory = TrajectoryConfig(route=name)
    world = WorldConfig()
    lighting = LightingConfig(switching=name == "seq3")
    path = None
    if trajectory_file is not None:
        path = str(trajectory_file)
        if not Path(path).is_file():
            raise SimConfigError(f"trajectory file not found: {path}")
        trajectory = replace(trajectory, route="file")
        world = replace(world, kind="room")
    return SimConfig(
        preset=name,
        seed=seed,
        duration_s=duration_s,
        trajectory_file=path,
        world=world,
        trajectory=trajectory,
        lighting=lighting,
    )


def world_config(
    world: str,
    pattern: str = "loop",
    seed: int = 0,
    duration_s: float | None = None,
    trajectory_file: str | Path | None = None,
    realism: bool | None = None,
) -> SimConfig:
    """The configuration of a flight of ``pattern`` (:data:`PATTERNS`) through ``world``
    (:data:`WORLDS`); ``world="room"`` flies ``trajectory_file`` in a room built around it.

    ``realism`` (default: on for every world but the warehouse) turns on the radar's
    environment returns (floor, ceiling, static clutter, floor multipath) and the MEMS gyro
    model (:class:`MemsGyroConfig`); the lights hang just under each world's ceiling.
    """
    if world not in WORLDS:
        raise SimConfigError(f"world must be one of {', '.join(WORLDS)}, got '{world}'")
    if world == "room":
        if trajectory_file is None:
            raise SimConfigError("world 'room' is built around a trajectory file: give one")
        if not Path(trajectory_file).is_file():
            raise SimConfigError(f"trajectory file not found: {trajectory_file}")
        route, name = "file", "room"
    else:
        if trajectory_file is not None:
            raise SimConfigError(f"a trajectory file flies in world 'room', not '{world}'")
        if pattern not in PATTERNS:
            raise SimConfigError(f"pattern must be one of {', '.join(PATTERNS)}, got '{pattern}'")
        route, name = pattern, f"{world}-{pattern}"
    world_cfg = WorldConfig(kind=world)
    ceiling = {
        "warehouse": world_cfg.wall_height_m,
        "room": world_cfg.wall_height_m,
        "office": world_cfg.office.height_m,
        "hall": world_cfg.hall.height_m,
        "garage": world_cfg.garage.height_m,
    }[world]
    lighting = LightingConfig(light_height_m=min(LightingConfig().light_height_m, ceiling - 0.1))
    realism = world != "warehouse" if realism is None else bool(realism)
    config = SimConfig(
        preset=name,
        seed=seed,
        duration_s=duration_s,
        trajectory_file=None if trajectory_file is None else str(trajectory_file),
        world=world_cfg,
        trajectory=TrajectoryConfig(route=route),
        lighting=lighting,
    )
    return with_realism(config, realism)


REALISM_REST_S = 2.0  # the MEMS worlds start at rest this long (a drone before take-off)


def with_realism(config: SimConfig, on: bool) -> SimConfig:
    """``config`` with the radar's environment returns, the MEMS gyro model and a start at rest
    of :data:`REALISM_REST_S` on (``on``) or off (the warehouse presets' radar, gyro and
    hovering start)."""
    return replace(
        config,
        radar=replace(config.radar, environment_returns=bool(on)),
        imu=replace(config.imu, gyro_model="mems" if on else "legacy"),
        trajectory=replace(config.trajectory, rest_s=REALISM_REST_S if on else 0.0),
    )
