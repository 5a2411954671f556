"""Every constant of the nuPlan closed-loop score, with its source, in one frozen dataclass.

Defaults reproduce nuPlan (motional/nuplan-devkit, the metric yamls under
``nuplan/planning/script/config/common/simulation_metric/``) including its quirks; the few
``corrected_*`` switches turn a quirk into the textbook behaviour (docs/metrics.md lists them).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ScoreConfig:
    """Constants of the closed-loop score. Units: m, s, m/s, m/s^2, m/s^3, rad/s, rad/s^2."""

    # --- A.3 combination (closed_loop_*_weighted_average.yaml)
    weight_progress: float = 5.0  # nuPlan: ego_progress_along_expert_route 5
    weight_ttc: float = 5.0  # nuPlan: time_to_collision_within_bound 5
    weight_speed_limit: float = 4.0  # nuPlan: speed_limit_compliance 4
    weight_comfort: float = 2.0  # nuPlan: ego_is_comfortable 2

    # --- B.0 shared thresholds
    stopped_speed_mps: float = 0.05  # nuPlan: is_track_stopped / ego stopped at collision, 5e-2 m/s
    ahead_angle_rad: float = 0.5235987755982988  # nuPlan idm/utils.py: "ahead" < 30 deg
    behind_angle_rad: float = 2.6179938779914944  # nuPlan idm/utils.py: "behind" > 150 deg
    connector_proximity_m: float = 5.0  # nuPlan route_extractor.get_route: previous connector < 5 m

    # --- B.1 no_ego_at_fault_collisions (no_ego_at_fault_collisions_statistics.yaml)
    max_violations_vru: int = 0  # nuPlan: max_violation_threshold_vru 0
    max_violations_vehicle: int = 0  # nuPlan: max_violation_threshold_vehicle 0
    max_violations_object: int = 1  # nuPlan: max_violation_threshold_object 1
    collision_mass_kg: float = 2000.0  # nuPlan collision_utils: ego_mass = agent_mass = 2000

    # --- B.2 drivable_area_compliance (drivable_area_compliance_statistics.yaml)
    drivable_tolerance_m: float = 0.3  # nuPlan: max_violation_threshold 0.3 m

    # --- B.3 driving_direction_compliance (driving_direction_compliance_statistics.yaml)
    direction_compliance_m: float = 2.0  # nuPlan: driving_direction_compliance_threshold 2 m
    direction_violation_m: float = 6.0  # nuPlan: driving_direction_violation_threshold 6 m
    direction_horizon_s: float = 1.0  # nuPlan: time_horizon 1 s

    # --- B.4 progress (ego_progress_along_expert_route / ego_is_making_progress yamls)
    progress_floor_m: float = 2.0  # nuPlan: score_progress_threshold 2 m (docs say 0.1; config wins)
    min_progress_ratio: float = 0.2  # nuPlan: min_progress_threshold 0.2

    # --- B.5 time_to_collision_within_bound (time_to_collision_within_bound_statistics.yaml)
    ttc_step_s: float = 0.1  # nuPlan: time_step_size 0.1 s
    ttc_horizon_s: float = 3.0  # nuPlan: time_horizon 3.0 s
    ttc_min_s: float = 0.95  # nuPlan: least_min_ttc 0.95 s
    ttc_ego_stopped_mps: float = 0.005  # nuPlan time_to_collision_within_bound.py: 5e-03 m/s
    #: nuPlan moves tracks along their box heading; True moves them along their velocity.
    corrected_ttc_heading: bool = False

    # --- B.6 speed_limit_compliance (speed_limit_compliance_statistics.yaml)
    max_overspeed_mps: float = 2.23  # nuPlan: max_overspeed_value_threshold 2.23 m/s

    # --- B.7 ego_is_comfortable (ego_*_statistics.yaml) and state_extractors.py windows
    min_lon_accel: float = -4.05  # nuPlan: ego_lon_acceleration min_bound
    max_lon_accel: float = 2.40  # nuPlan: ego_lon_acceleration max_bound
    max_abs_lat_accel: float = 4.89  # nuPlan: ego_lat_acceleration max_bound
    max_abs_yaw_accel: float = 1.93  # nuPlan: ego_yaw_acceleration max_bound
    max_abs_yaw_rate: float = 0.95  # nuPlan: ego_yaw_rate max_bound
    max_abs_lon_jerk: float = 4.13  # nuPlan: ego_lon_jerk max_bound
    max_abs_jerk: float = 8.37  # nuPlan: ego_jerk max_bound
    accel_window: int = 8  # nuPlan state_extractors: savgol window min(8, n), poly 2
    accel_poly: int = 2
    jerk_window: int = 15  # nuPlan: jerk window min(15, n), poly 2
    jerk_poly: int = 2
    #: nuPlan's yaw extractors drop their window argument and use the helper default 5.
    yaw_window: int = 5
    yaw_rate_poly: int = 2
    yaw_accel_poly: int = 3
    #: nuPlan rounds smoothed accelerations and jerks to 8 decimals before testing bounds.
    comfort_round_decimals: int = 8
    #: nuPlan shifts the acceleration to the centre with +d*(omega^2 + alpha) on x only;
    #: True uses the rigid-body shift (x: -d*omega^2, y: +d*alpha).
    corrected_center_accel: bool = False
