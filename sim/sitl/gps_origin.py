"""The autopilot's local NED origin (the estimator's origin) and SET_GPS_GLOBAL_ORIGIN /
GPS_GLOBAL_ORIGIN, as each flavour moves or refuses it.

The origin is a point in the scenario's NED; a local position (LOCAL_POSITION_NED, a
LOCAL_NED setpoint, HOME_POSITION x/y/z) is the scenario position minus it, so latitude and
longitude (which go through the scenario's ``home``) never change when it moves.

PX4 (``MavlinkReceiver::handle_message_set_gps_global_origin``, target system 1 only; EKF2
``Ekf::setEkfGlobalOrigin``): a valid origin is taken at any time and the local position is
reset into it (the vehicle stays where it is); the message is always answered with
GPS_GLOBAL_ORIGIN, built before EKF2 has taken the new origin, so carrying the old one; the
GPS_GLOBAL_ORIGIN stream then sends the new one. ArduPilot (``GCS_MAVLINK::set_ekf_origin``,
EKF3 ``setOriginLLH``/``setOrigin``): only while no origin is set, i.e. before the first GPS
fix (the SITL's boot); afterwards ignored without an answer. Sources and deviations:
sim/sitl/CONTRACT.md "Local frame".

PX4's GPS_GLOBAL_ORIGIN stream (``streams/GPS_GLOBAL_ORIGIN.hpp``) sends only when the origin
changed since it last sent one (or when asked): ``on_change``. HOME_POSITION's x, y, z are
home in the local frame of when home was set (commander ``HomePosition``): PX4 keeps them
through an origin move, and re-sets home where the vehicle stands when, disarmed and landed,
those x, y, z are off its local position by more than its accuracy (``home_local``).
ArduPilot computes them from the current origin each time.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.sitl.kinematics import KinematicState
from sim.sitl.modes import PX4
from sim.sitl.outputs import SYSID, Outputs, SimClock
from sim.sitl.scenario import Scenario

EARTH_RADIUS_M = 6378137.0  # as telemetry.latlon: one flat earth about the scenario's home
# PX4 Ekf::setEkfGlobalOrigin: "anywhere between the Mariana Trench and edge of Space".
PX4_ALT_MIN_M, PX4_ALT_MAX_M = -12_000.0, 100_000.0
# GPS_GLOBAL_ORIGIN.hpp: a change of the reference beyond LLA_MIN_DIFF (1e-7 deg) or 1 mm.
LLA_MIN_DIFF_DEG, ALT_MIN_DIFF_M = 1e-7, 0.001
# HomePosition.hpp kMinHomePositionChangeEPH / EPV; the accuracies are the SITL's GPS_RAW_INT
# eph / epv (telemetry.gps_raw: 80 and 120 cm), standing in for EKF2's.
HOME_CHANGE_MIN_XY_M, HOME_CHANGE_MIN_Z_M = 1.0, 1.5
EPH_M, EPV_M = 0.8, 1.2


class GpsOrigin:
    msg_ids = frozenset({mavlink.MAVLINK_MSG_ID_SET_GPS_GLOBAL_ORIGIN})

    def __init__(
        self,
        flavour: str,
        scenario: Scenario,
        clock: SimClock,
        out: Outputs,
        position_valid: Callable[[], bool],
        state: KinematicState | None = None,
    ) -> None:
        self.px4 = flavour == PX4
        self.state = state  # the vehicle, for PX4's home re-set on the ground
        self.scenario = scenario
        self.clock = clock
        self.out = out
        self._position_valid = position_valid
        self.ned_m: tuple[float, float, float] = scenario.local_origin_ned_m
        # When the estimator set its origin (PX4's ref_timestamp): its first GPS fix, when
        # the SITL's boot ends; ArduPilot's is set then too unless a client set it first.
        self.set_us = int(round(scenario.vehicle.prearm_delay_s * 1e6))
        self.client_set = False
        self.home_origin_ned_m = self.ned_m  # the origin when home was last set
        # What PX4's stream last sent (lat, lon, alt, ref_timestamp); None: send the next.
        self._last_sent: tuple[float, float, float, int] | None = None

    def _booting(self) -> bool:
        return self.clock.t_s < self.scenario.vehicle.prearm_delay_s  # no GPS fix yet

    # ------------------------------------------------------------------ frames
    def to_local(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        o = self.ned_m
        return north_m - o[0], east_m - o[1], down_m - o[2]

    def geodetic(self) -> tuple[float, float, float]:
        """The origin as (lat_deg, lon_deg, alt_m AMSL)."""
        h = self.scenario.home
        n, e, d = self.ned_m
        lat = h.lat_deg + math.degrees(n / EARTH_RADIUS_M)
        lon = h.lon_deg + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(h.lat_deg))))
        return lat, lon, h.alt_m - d

    def _ned_of(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        h = self.scenario.home
        n = math.radians(lat_deg - h.lat_deg) * EARTH_RADIUS_M
        e = math.radians(lon_deg - h.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(h.lat_deg))
        return n, e, h.alt_m - alt_m

    # ------------------------------------------------------------------ the message
    def message(self):
        """GPS_GLOBAL_ORIGIN, or None while there is no origin to send: none before the first
        fix unless a client set one; PX4's stream also needs a global position
        (``xy_global && z_global``), ArduPilot's ``send_ekf_origin`` only an origin."""
        if not self._position_ok():
            return None
        lat, lon, alt = self.geodetic()
        t_us = self.set_us if self.px4 else self.clock.t_us  # ref_timestamp / micros64()
        self._last_sent = (lat, lon, alt, self.set_us)
        return self.out.mav.gps_global_origin_encode(
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)), t_us
        )

    def on_change(self):
        """PX4's stream: GPS_GLOBAL_ORIGIN only when the origin differs from the one last
        sent (``_force_next_send`` after boot and after each request)."""
        last = self._last_sent
        if last is not None:
            lat, lon, alt = self.geodetic()
            if not (
                last[3] != self.set_us
                or abs(last[0] - lat) > LLA_MIN_DIFF_DEG
                or abs(last[1] - lon) > LLA_MIN_DIFF_DEG
                or abs(last[2] - alt) > ALT_MIN_DIFF_M
            ):
                return None
        return self.message()

    def _position_ok(self) -> bool:
        return (not self._booting() or self.client_set) and (not self.px4 or self._position_valid())

    def _send(self) -> None:
        m = self.message()
        if m is not None:
            self.out.send(m)

    # ------------------------------------------------------------------ home
    def home_set(self) -> None:
        """Home was set now (arming): its local x, y, z are in the current frame."""
        self.home_origin_ned_m = self.ned_m

    def home_local(self, home_ned: tuple[float, float, float]) -> tuple[float, float, float]:
        """HOME_POSITION x, y, z of ``home_ned`` (scenario NED). PX4: in the frame of when home
        was set (``HomePosition::setHomePosition`` / ``fillLocalHomePos``; ``check_home``
        first); ArduPilot: from the current origin (``send_home_position``)."""
        if self.px4:
            o = self.home_origin_ned_m
            return home_ned[0] - o[0], home_ned[1] - o[1], home_ned[2] - o[2]
        return self.to_local(*home_ned)

    def check_home(self) -> None:
        """PX4's commander ``HomePosition::update`` while disarmed and landed: home is set
        again where the vehicle is if ``hasMovedFromCurrentHomeLocation`` (home's x, y, z against the
        local position, beyond max(2 eph, 1 m) / max(2 epv, 1.5 m)). Evaluated only once the
        origin moved since home was set: a vehicle landed elsewhere keeps its home here."""
        st = self.state
        if not self.px4 or st is None or st.armed or not st.on_ground:
            return
        if self.home_origin_ned_m == self.ned_m:
            return
        o, p, h = self.home_origin_ned_m, self.to_local(*st.pos), st.home_ned
        hx, hy, hz = h[0] - o[0], h[1] - o[1], h[2] - o[2]
        moved_xy = math.hypot(p[0] - hx, p[1] - hy) > max(2 * EPH_M, HOME_CHANGE_MIN_XY_M)
        moved_z = abs(p[2] - hz) > max(2 * EPV_M, HOME_CHANGE_MIN_Z_M)
        if moved_xy or moved_z:
            st.home_ned = (st.pos[0], st.pos[1], st.home_ned[2])
            self.home_origin_ned_m = self.ned_m
            self.out.event("home_reset", home_ned_m=list(st.home_ned))

    def handle(self, msg) -> None:
        lat, lon, alt_m = msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3
        if self.px4:
            if msg.target_system != SYSID:  # PX4 compares with its own id: 0 is not taken
                self.out.count("rx_origin_other_target")
                self._send()
            elif abs(lat) <= 90 and abs(lon) <= 180 and PX4_ALT_MIN_M < alt_m < PX4_ALT_MAX_M:
                self._send()  # handle_request_message_command: EKF2 has not run yet
                self._move(lat, lon, alt_m)  # the stream sends the new one at its next slot
                self.check_home()
            else:
                self.out.count("rx_origin_refused")  # setEkfGlobalOrigin false: FAILED, internal
                self._send()
            return
        if msg.target_system not in (0, SYSID):
            self.out.count("rx_origin_other_target")
            return
        if abs(msg.latitude) > 900_000_000 or abs(msg.longitude) > 1_800_000_000:
            self.out.count("rx_origin_refused")  # check_latlng: "silently drop the request"
            return
        if not self._booting() or self.client_set:
            self.out.count("rx_origin_refused")  # an origin is set: EKF3 validOrigin
            return
        # Location.alt is in cm: packet.altitude / 10 (C division, towards zero).
        self._move(lat, lon, int(msg.altitude / 10) * 0.01)
        self._send()  # set_ekf_origin: MSG_ORIGIN

    def _move(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        self.ned_m = self._ned_of(lat_deg, lon_deg, alt_m)
        self.set_us = self.clock.t_us
        self.client_set = True
        self.out.count("rx_origin_set")
        self.out.event(
            "gps_origin_set", lat_deg=lat_deg, lon_deg=lon_deg, alt_m=alt_m, origin_ned_m=list(self.ned_m)
        )
