"""The files' values onto what the sans-I/O core decides with: one function per target type.

Every file kind comes through here: the service configuration (:func:`core_config`), a
scenario and a campaign's encounters (``companion.evaluation.closed_loop.avoider_config``
calls :func:`avoider_config`), so that a key means the same to the avoider whichever file
set it.
"""

from __future__ import annotations

import math
from dataclasses import replace

from companion.core.airframe_guard import GuardSettings
from companion.core.clock import ClockSettings
from companion.core.ingest import IngestSettings
from companion.core.pipeline import CoreConfig, VehicleSettings
from companion.core.session import SessionSettings
from companion.core.settings import AvoiderConfig
from companion.core.world import WorldSettings
from companion.schema.sections import TIE_SIDES, AvoidanceSection
from companion.schema.service import CompanionConfig, SafetyConfig
from guidance.limits import VehicleLimits
from guidance.scenario import AvoidanceSettings
from guidance.track_filter import TrackFilterSettings


def track_filter_settings(section: AvoidanceSection) -> TrackFilterSettings:
    """What the receiver assumes of its tracks' reports, from an ``avoidance:`` section."""
    return TrackFilterSettings(
        position_sigma_m=section.track_position_sigma_m,
        velocity_sigma_m_s=section.track_velocity_sigma_m_s,
        acceleration_sigma_m_s2=section.track_acceleration_sigma_m_s2,
        acceleration_max_m_s2=section.track_acceleration_max_m_s2,
        time_sigma_s=section.track_time_sigma_s,
        sigmas=section.uncertainty_sigmas,
        approach_horizon_s=section.alert_horizon_s,
    )


def avoidance_settings(
    section: AvoidanceSection,
    *,
    nav_gain: float | None = None,
    b1_per_s: float | None = None,
    side: str | None = None,
    resume: bool = True,
) -> AvoidanceSettings:
    """How the ownship avoids, from an ``avoidance:`` section and (a scenario's ``law:``) the
    law's parameters fixed as given: N, b1 (1/s), the side (right, left) and whether the
    cruise velocity is resumed once clear."""
    return AvoidanceSettings(
        separation_margin_m=section.separation_margin_m,
        alert_horizon_s=section.alert_horizon_s,
        alert_confirm_s=section.alert_confirm_s,
        alert_confirm_cpa_fraction=section.alert_confirm_cpa_fraction,
        clear_hysteresis_s=section.clear_hysteresis_s,
        replan_velocity_tolerance_m_s=section.replan_velocity_tolerance_m_s,
        turn_continues_s=section.turn_continues_s,
        urgent_replan_s=section.urgent_replan_s,
        lost_track_growth_m_s=section.lost_track_growth_m_s,
        tracks=track_filter_settings(section),
        allow_vertical=section.allow_vertical,
        allow_speed_change=section.allow_speed_change,
        tie_side=TIE_SIDES[section.tie_break],
        recover_load_fraction=section.recover_load_fraction,
        min_altitude_agl_m=section.min_altitude_agl_m,
        altitude_band_m=section.altitude_band_m,
        early_hand_back=section.early_hand_back,
        fixed_nav_gain=nav_gain,
        fixed_b1_per_s=b1_per_s,
        fixed_side=None if side is None else TIE_SIDES[side],
        resume=resume,
    )


def avoider_config(
    avoidance: AvoidanceSettings,
    limits: VehicleLimits,
    *,
    velocity_time_constant_s: float,
    safety: SafetyConfig | None = None,
) -> AvoiderConfig:
    """The avoider's settings: how it avoids, what the airframe can fly, the autopilot's
    velocity response (s) and, for the service, its ``safety:`` section (a simulation has no
    stale data, pilot or excluded mode: the core's defaults)."""
    stops = {}
    if safety is not None:
        stops = dict(
            state_timeout_s=safety.state_timeout_s,
            retake_after_pilot_override=safety.retake_after_pilot_override,
            excluded_modes=tuple(safety.excluded_modes),
            takeover_timeout_s=safety.takeover_timeout_s,
            follow_tolerance_m_s=safety.follow_tolerance_m_s,
            follow_timeout_s=safety.follow_timeout_s,
            airframe_fallback_mode=FALLBACK_MODES[safety.airframe_fallback],
        )
    a = avoidance
    return AvoiderConfig(
        limits=limits,
        separation_margin_m=a.separation_margin_m,
        alert_horizon_s=a.alert_horizon_s,
        alert_confirm_s=a.alert_confirm_s,
        alert_confirm_cpa_fraction=a.alert_confirm_cpa_fraction,
        clear_hysteresis_s=a.clear_hysteresis_s,
        replan_velocity_tolerance_m_s=a.replan_velocity_tolerance_m_s,
        turn_continues_s=a.turn_continues_s,
        urgent_replan_s=a.urgent_replan_s,
        lost_track_growth_m_s=a.lost_track_growth_m_s,
        tracks=a.tracks,
        allow_vertical=a.allow_vertical,
        allow_speed_change=a.allow_speed_change,
        tie_side=a.tie_side,
        velocity_time_constant_s=velocity_time_constant_s,
        recover_load_fraction=a.recover_load_fraction,
        min_altitude_agl_m=a.min_altitude_agl_m,
        altitude_band_m=a.altitude_band_m,
        resume=a.resume,
        early_hand_back=a.early_hand_back,
        fixed_nav_gain=a.fixed_nav_gain,
        fixed_b1_per_s=a.fixed_b1_per_s,
        fixed_side=a.fixed_side,
        synthesis=a.synthesis,
        **stops,
    )


FALLBACK_MODES = {"restore": "", "loiter": "LOITER", "rtl": "RTL"}
"""``safety.airframe_fallback`` as the mode name asked for ("": the mode taken from)."""


def flown_limits(cfg: CompanionConfig) -> VehicleLimits:
    """The limits the service plans and commands with: a fixed wing's load factor is also held
    to the g tan(bank) of its bank limit (a coordinated turn pulls no more)."""
    if cfg.vehicle.frame != "fixed_wing":
        return cfg.limits
    bank_g = math.tan(math.radians(cfg.vehicle.max_bank_deg))
    return replace(cfg.limits, max_load_factor_g=min(cfg.limits.max_load_factor_g, bank_g))


def guard_settings(cfg: CompanionConfig) -> GuardSettings:
    """The airframe guard's limits (a fixed wing's, while commanded), from a configuration."""
    s = cfg.safety
    return GuardSettings(
        min_airspeed_m_s=cfg.limits.min_speed_m_s,
        max_airspeed_m_s=cfg.limits.max_speed_m_s,
        max_bank_rad=math.radians(cfg.vehicle.max_bank_deg),
        max_altitude_error_m=s.max_altitude_error_m,
        bank_tolerance_rad=math.radians(s.bank_tolerance_deg),
        confirm_s=s.airframe_confirm_s,
        follow_timeout_s=s.turn_follow_timeout_s,
    )


def world_settings(cfg: CompanionConfig) -> WorldSettings:
    """The track table's settings from a service configuration."""
    s = cfg.safety
    return WorldSettings(
        ownship_radius_m=cfg.vehicle.radius_m,
        intruder_radius_m=cfg.avoidance.intruder_radius_m,
        track_timeout_s=s.track_timeout_s,
        heartbeat_timeout_s=s.heartbeat_timeout_s,
        max_tracks=s.max_tracks,
        max_track_range_m=s.max_track_range_m,
        obstacle_radius_m=cfg.avoidance.obstacle_radius_m,
        obstacle_timeout_s=s.obstacle_timeout_s,
        max_obstacles=s.max_obstacles,
        tracks=track_filter_settings(cfg.avoidance),
    )


def ingest_settings(cfg: CompanionConfig) -> IngestSettings:
    """What ingest accepts, from a service configuration."""
    return IngestSettings(
        target_system=cfg.connection.target_system,
        ownship_icao=cfg.traffic.ownship_icao,
        max_track_speed_m_s=cfg.safety.max_track_speed_m_s,
        ownship_remote_id=cfg.traffic.ownship_remote_id,
    )


def session_settings(cfg: CompanionConfig) -> SessionSettings:
    """The handshake's and the pacing's settings, from a service configuration."""
    c, v = cfg.connection, cfg.vehicle
    return SessionSettings(
        setpoint_rate_hz=c.setpoint_rate_hz,
        status_text=cfg.logging.status_text,
        collision_messages=cfg.logging.collision_messages,
        position_rate_hz=c.position_rate_hz,
        attitude_rate_hz=c.attitude_rate_hz,
        limits=flown_limits(cfg),
        max_bank_rad=math.radians(v.max_bank_deg),
        velocity_time_constant_s=v.velocity_time_constant_s,
        min_airspeed_margin_m_s=v.min_airspeed_margin_m_s,
        altitude_band_m=cfg.avoidance.altitude_band_m,
    )


def vehicle_settings(cfg: CompanionConfig) -> VehicleSettings:
    """The airframe and autopilot kind, from a service configuration."""
    return VehicleSettings(frame=cfg.vehicle.frame, flavour=cfg.vehicle.flavour)


def service_avoider_config(cfg: CompanionConfig) -> AvoiderConfig:
    """The avoider's settings from a service configuration (through :func:`avoider_config`)."""
    config = avoider_config(
        avoidance_settings(cfg.avoidance),
        flown_limits(cfg),
        velocity_time_constant_s=cfg.vehicle.velocity_time_constant_s,
        safety=cfg.safety,
    )
    if cfg.vehicle.frame == "fixed_wing":
        # Its autopilot holds the airspeed and flies turns, not velocities: the airframe
        # guard watches how it follows instead.
        config = replace(config, follow_tolerance_m_s=math.inf)
    return config


def core_config(cfg: CompanionConfig) -> CoreConfig:
    """The sans-I/O core's settings from a service configuration."""
    return CoreConfig(
        avoider=service_avoider_config(cfg),
        world=world_settings(cfg),
        ingest=ingest_settings(cfg),
        session=session_settings(cfg),
        clock=ClockSettings(),
        vehicle=vehicle_settings(cfg),
        guard=guard_settings(cfg),
    )
