"""Scripted traffic: intruders from the scenario, reported as ADSB_VEHICLE (or as other MAVLink
systems' GLOBAL_POSITION_INT, as Remote ID OPEN_DRONE_ID_LOCATION from the vehicle's own
receiver, or as UTM_GLOBAL_POSITION), with configurable rate, dropouts, noise and latency.

Remote ID and UTM reports carry their own time: the mock's UTC is ``UTC_AT_START_S`` plus the
sim time. Remote ID is encoded as the standard says: course cdeg (36100 unknown), speeds cm/s
(saturated at 254.25 m/s and +-62 m/s), the geodetic and barometric altitudes (the mock has
no geoid and a standard atmosphere: both are its altitude), accuracy classes, seconds after
the UTC hour; id_or_mac is the sender's MAC (six bytes). UTM states its fields' validity in
its flags, its accuracies as standard deviations, and its uas_id as binary bytes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_mock.encounter import Body
from sitl_mock.geodesy import ned_to_geodetic

UTC_AT_START_S = 1_735_689_600.0
"""The mock's UTC at sim time 0: 2025-01-01 00:00:00."""
ODID_RECEIVER = (0, mav.MAV_COMP_ID_ODID_TXRX_1)
"""Who republishes other drones' Remote ID: a receiver on the vehicle's own system (0: the
mock's own system id)."""
UTM_FLAGS = (
    mav.UTM_DATA_AVAIL_FLAGS_TIME_VALID
    | mav.UTM_DATA_AVAIL_FLAGS_UAS_ID_AVAILABLE
    | mav.UTM_DATA_AVAIL_FLAGS_POSITION_AVAILABLE
    | mav.UTM_DATA_AVAIL_FLAGS_ALTITUDE_AVAILABLE
    | mav.UTM_DATA_AVAIL_FLAGS_RELATIVE_ALTITUDE_AVAILABLE
    | mav.UTM_DATA_AVAIL_FLAGS_HORIZONTAL_VELO_AVAILABLE
    | mav.UTM_DATA_AVAIL_FLAGS_VERTICAL_VELO_AVAILABLE
)

HORIZONTAL_CLASSES = ((12, 1.0), (11, 3.0), (10, 10.0), (9, 30.0), (8, 92.6), (7, 185.2))
"""MAV_ODID_HOR_ACC classes from the finest, with their bounds (m)."""
VERTICAL_CLASSES = ((6, 1.0), (5, 3.0), (4, 10.0), (3, 25.0), (2, 45.0), (1, 150.0))
SPEED_CLASSES = ((4, 0.3), (3, 1.0), (2, 3.0), (1, 10.0))

ADSB_VALID_FLAGS = (
    mav.ADSB_FLAGS_VALID_COORDS
    | mav.ADSB_FLAGS_VALID_ALTITUDE
    | mav.ADSB_FLAGS_VALID_HEADING
    | mav.ADSB_FLAGS_VALID_VELOCITY
    | mav.ADSB_FLAGS_VALID_CALLSIGN
)


def scripted_velocity(body: Body, velocity_m_s: NDArray, t_s: float, dt_s: float) -> NDArray:
    """An intruder's velocity (NED m/s) after the step of ``dt_s`` from vehicle time ``t_s``.

    A turn rotates the horizontal velocity by turn_rate * dt, clockwise seen from above for a
    positive rate (north turns toward east: a right turn); a climb sets the vertical speed,
    positive up. Manoeuvres that overlap are flown together."""
    north, east, down = (float(x) for x in velocity_m_s)
    for m in body.manoeuvres:
        if not m.active(t_s):
            continue
        turn = m.turn_rate_rad_s * dt_s
        c, s = math.cos(turn), math.sin(turn)
        north, east = c * north - s * east, s * north + c * east
        if m.climb_rate_m_s is not None:
            down = -m.climb_rate_m_s
    return np.array([north, east, down])


@dataclass(frozen=True)
class TrafficConfig:
    """How the traffic is reported: the same model as a campaign's sensor. Each intruder is
    reported every ``1 / rate_hz`` s; each report carries a first-order Gauss-Markov error
    (per horizontal axis ``position_noise_m``, vertically ``vertical_noise_m``, velocity
    ``velocity_noise_m_s`` per horizontal axis and half that vertically, correlation time
    ``error_correlation_s``); it is sent ``latency_s`` +- ``latency_spread_s`` (uniform) after
    its time with that age, rounded to a second, as its tslc; with ``dropout_probability`` a
    report begins a drop-out that loses it and every report for an exponential
    ``dropout_burst_s`` (mean) after it."""

    rate_hz: float = 2.0
    """Reports per second of vehicle time, per intruder."""
    dropout_probability: float = 0.0
    """Chance that a report begins a drop-out."""
    position_noise_m: float = 0.0
    """Standard deviation of each horizontal axis' position error."""
    velocity_noise_m_s: float = 0.0
    latency_s: float = 0.0
    """Mean age of a report when it is sent."""
    seed: int = 1
    simulated_flag: bool = True
    """Set ADSB_FLAGS_SIMULATED, as ArduPilot's simulated traffic does."""
    vertical_noise_m: float | None = None
    """Standard deviation of the vertical position error (None: position_noise_m)."""
    error_correlation_s: float = 0.0
    latency_spread_s: float = 0.0
    dropout_burst_s: float = 0.0


SENSORS = {
    # (EPU m, VEPU m, NACv m/s): the 95 % bounds of the NACp / NACv categories.
    "nacp-11": (3.0, 4.0, 0.3),
    "nacp-10": (10.0, 15.0, 1.0),
    "nacp-9": (30.0, 45.0, 3.0),
    "nacp-8": (92.6, 92.6, 10.0),
}
"""ADS-B accuracy categories at 1 Hz, 1 +- 0.5 s late, 5 % of reports beginning a 2 s
drop-out, errors correlated over 10 s."""


def traffic_config(values: dict) -> TrafficConfig:
    """The traffic a ``mock.traffic`` section describes: its ``sensor`` category's numbers,
    with any given apart. A 2D Gaussian error of sigma per axis is within 2.448 sigma 95 % of
    the time, a 1D one within 1.96 sigma."""
    given = {k: v for k, v in values.items() if v is not None and k != "sensor"}
    sensor = values.get("sensor")
    base: dict = {}
    if sensor is not None:
        epu, vepu, nacv = SENSORS[sensor]
        base = {
            "rate_hz": 1.0,
            "position_noise_m": epu / 2.448,
            "vertical_noise_m": vepu / 1.96,
            "velocity_noise_m_s": nacv / 2.448,
            "error_correlation_s": 10.0,
            "latency_s": 1.0,
            "latency_spread_s": 0.5,
            "dropout_probability": 0.05,
            "dropout_burst_s": 2.0,
        }
    return TrafficConfig(**{**base, **given})


@dataclass
class Intruder:
    body: Body
    icao: int
    callsign: str
    report: str  # "adsb", "system", "remote_id" or "utm"
    system_id: int
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    next_report_s: float = 0.0
    absent: tuple[tuple[float, float], ...] = ()
    """Windows (start_s, end_s) of vehicle time in which nothing is reported (drop-outs)."""


class Traffic:
    """Propagates the intruders and yields the messages that report them."""

    def __init__(
        self,
        intruders: list[Intruder],
        config: TrafficConfig,
        home: tuple[float, float, float],
    ) -> None:
        self.intruders = intruders
        self.config = config
        self.home = home
        self.rng = np.random.default_rng(config.seed)
        self._pending: list[tuple[float, int, object]] = []
        self._sent = 0
        self._dropped_until = [-math.inf] * len(intruders)
        self._error = [np.zeros(6) for _ in intruders]
        self._error_t = [-math.inf] * len(intruders)

    def step(self, dt: float, t_s: float) -> None:
        """Fly every intruder one step of ``dt`` s from vehicle time ``t_s``."""
        for it in self.intruders:
            if it.body.manoeuvres:
                it.velocity_m_s = scripted_velocity(it.body, it.velocity_m_s, t_s, dt)
            it.position_m = it.position_m + it.velocity_m_s * dt

    def due(self, t_s: float, codec) -> list[tuple[object, int]]:
        """Messages to send now, each with the system id to send it as."""
        return [(msg, sysid) for msg, sysid, _ in self.due_from(t_s, codec)]

    def due_from(self, t_s: float, codec) -> list[tuple[object, int, int]]:
        """Messages to send now, each with the system and component id to send it as (0: the
        mock's own)."""
        cfg = self.config
        reports = []
        for j, it in enumerate(self.intruders):
            if t_s + 1e-9 < it.next_report_s:
                continue
            it.next_report_s = t_s + 1.0 / cfg.rate_hz
            if any(a <= t_s < b for a, b in it.absent):
                continue
            if t_s < self._dropped_until[j]:
                continue
            if cfg.dropout_probability and self.rng.random() < cfg.dropout_probability:
                if cfg.dropout_burst_s:
                    self._dropped_until[j] = t_s + self.rng.exponential(cfg.dropout_burst_s)
                continue
            e = self._report_error(j, t_s)
            age = cfg.latency_s
            if cfg.latency_spread_s:
                age = max(0.0, age + self.rng.uniform(-cfg.latency_spread_s, cfg.latency_spread_s))
            reports.append((it, it.position_m + e[:3], it.velocity_m_s + e[3:], age))
        if reports:
            # One conversion for all of this step's reports: its cost is per call, not per point.
            lat, lon, alt = ned_to_geodetic(np.array([r[1] for r in reports]), self.home)
            for k, (it, _, vel, age) in enumerate(reports):
                geo = (float(lat[k]), float(lon[k]), float(alt[k]))
                msg = self._encode(it, geo, vel, t_s, codec, age)
                self._sent += 1
                self._pending.append((t_s + age, self._sent, msg))
            self._pending.sort(key=lambda item: (item[0], item[1]))
        out = []
        while self._pending and self._pending[0][0] <= t_s + 1e-9:
            out.append(self._pending.pop(0)[2])
        return out

    def _report_error(self, j: int, t_s: float) -> NDArray:
        """Intruder ``j``'s position (3) and velocity (3) error at ``t_s``: Gauss-Markov over
        its reports."""
        cfg = self.config
        vertical = cfg.position_noise_m if cfg.vertical_noise_m is None else cfg.vertical_noise_m
        v = cfg.velocity_noise_m_s
        sigma = np.array([cfg.position_noise_m, cfg.position_noise_m, vertical, v, v, 0.5 * v])
        if not sigma.any():
            return np.zeros(6)
        fresh = self.rng.standard_normal(6) * sigma
        if cfg.error_correlation_s > 0.0 and math.isfinite(self._error_t[j]):
            a = math.exp(-(t_s - self._error_t[j]) / cfg.error_correlation_s)
            fresh = a * self._error[j] + math.sqrt(1.0 - a * a) * fresh
        self._error[j], self._error_t[j] = fresh, t_s
        return fresh

    def _encode(
        self,
        it: Intruder,
        geo: tuple[float, float, float],
        vel,
        t_s: float,
        codec,
        age_s: float = 0.0,
    ):
        lat, lon, alt = geo
        ground = math.hypot(vel[0], vel[1])
        course = math.degrees(math.atan2(vel[1], vel[0])) % 360.0
        if it.report == "remote_id":
            return (self._remote_id(it, geo, vel, t_s, codec), *ODID_RECEIVER)
        if it.report == "utm":
            return self._utm(it, geo, vel, t_s, codec), it.system_id, mav.MAV_COMP_ID_AUTOPILOT1
        if it.report == "system":
            msg = codec.global_position_int_encode(
                int(t_s * 1000) & 0xFFFFFFFF,
                round(float(lat) * 1e7),
                round(float(lon) * 1e7),
                round(float(alt) * 1000),
                round((float(alt) - self.home[2]) * 1000),
                round(vel[0] * 100),
                round(vel[1] * 100),
                round(vel[2] * 100),
                round(course * 100) % 36000,
            )
            return msg, it.system_id, 0
        flags = ADSB_VALID_FLAGS | (mav.ADSB_FLAGS_SIMULATED if self.config.simulated_flag else 0)
        msg = codec.adsb_vehicle_encode(
            it.icao,
            round(float(lat) * 1e7),
            round(float(lon) * 1e7),
            mav.ADSB_ALTITUDE_TYPE_GEOMETRIC,
            round(float(alt) * 1000),
            round(course * 100) % 36000,
            min(round(ground * 100), 0xFFFF),
            max(-32768, min(32767, round(-vel[2] * 100))),
            it.callsign.encode("ascii")[:9],
            mav.ADSB_EMITTER_TYPE_LIGHT,
            min(round(age_s), 255),
            flags,
            1200,
        )
        return msg, 0, 0

    def _remote_id(self, it: Intruder, geo, vel, t_s: float, codec):
        lat, lon, alt = geo
        ground = math.hypot(vel[0], vel[1])
        # A drone that hovers has no course over ground.
        direction = (
            round(math.degrees(math.atan2(vel[1], vel[0])) % 360.0 * 100) % 36000
            if ground >= 0.01
            else 36100
        )
        mac = [0x02, 0x4D, 0x4F, 0x43, 0x4B, (it.icao & 0xFF)] + [0] * 14
        return codec.open_drone_id_location_encode(
            0,
            0,
            mac,
            mav.MAV_ODID_STATUS_AIRBORNE,
            direction,
            min(round(ground * 100), 25425),
            max(-6200, min(6200, round(-vel[2] * 100))),
            round(float(lat) * 1e7),
            round(float(lon) * 1e7),
            float(alt),
            float(alt),
            mav.MAV_ODID_HEIGHT_REF_OVER_TAKEOFF,
            float(alt) - self.home[2],
            self._odid_class(self.config.position_noise_m * 2.448, HORIZONTAL_CLASSES),
            self._odid_class(self.config.position_noise_m * 1.96, VERTICAL_CLASSES),
            mav.MAV_ODID_VER_ACC_10_METER,
            self._odid_class(self.config.velocity_noise_m_s * 1.96, SPEED_CLASSES),
            (UTC_AT_START_S + t_s) % 3600.0,
            mav.MAV_ODID_TIME_ACC_0_1_SECOND,
        )

    @staticmethod
    def _odid_class(bound: float, classes: tuple[tuple[int, float], ...]) -> int:
        """The finest Remote ID accuracy class whose bound the 95 % error stays within (0,
        unknown, when none of these does)."""
        for code, limit in classes:
            if bound < limit:
                return code
        return 0

    def _utm(self, it: Intruder, geo, vel, t_s: float, codec):
        lat, lon, alt = geo
        uas_id = [0xA5, 0x5A, *it.icao.to_bytes(3, "big")] + [0] * 13
        cm_s = [max(-32768, min(32767, round(v * 100))) for v in vel]
        return codec.utm_global_position_encode(
            int((UTC_AT_START_S + t_s) * 1e6),
            uas_id,
            round(float(lat) * 1e7),
            round(float(lon) * 1e7),
            round(float(alt) * 1000),
            round((float(alt) - self.home[2]) * 1000),
            *cm_s,
            round(max(self.config.position_noise_m, 1.0) * 1000),
            round(max(self.config.position_noise_m, 1.0) * 1000),
            round(max(self.config.velocity_noise_m_s, 0.1) * 100),
            0,
            0,
            0,
            min(round(100 / self.config.rate_hz), 0xFFFF),
            mav.UTM_FLIGHT_STATE_AIRBORNE,
            UTM_FLAGS,
        )
