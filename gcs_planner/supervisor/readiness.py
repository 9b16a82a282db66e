"""Is a vehicle ready to arm? From what it says (pure): SYS_STATUS, EKF_STATUS_REPORT, home,
STATUSTEXT.

ArduCopter refuses to arm for a while after boot (~40 s at speed-up 1) and says why in
STATUSTEXT (``Arm: AHRS: waiting for home``, ``PreArm: ...``); its SYS_STATUS pre-arm bit turns
healthy and its EKF reports an absolute position when it is ready. A vehicle that never sends
one of these is judged on the others (the simulator sends no EKF report).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

PREARM_BIT = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
EKF_NEEDED = (
    mavlink2.EKF_ATTITUDE
    | mavlink2.EKF_VELOCITY_HORIZ
    | mavlink2.EKF_POS_HORIZ_ABS
    | mavlink2.EKF_POS_VERT_ABS
)
EKF_BAD = mavlink2.EKF_UNINITIALIZED | mavlink2.EKF_GPS_GLITCHING
_ARMING_WORDS = ("arm", "prearm", "ekf", "ahrs", "gps", "fence", "waiting")


@dataclass
class Readiness:
    sensors_present: int | None = None
    sensors_health: int | None = None
    ekf_flags: int | None = None
    home_known: bool = False
    texts: deque[tuple[float, int, str]] = field(default_factory=lambda: deque(maxlen=20))

    def sys_status(self, present: int, enabled: int, health: int) -> None:
        self.sensors_present, self.sensors_health = present, health

    def ekf(self, flags: int) -> None:
        self.ekf_flags = flags

    def home(self) -> None:
        self.home_known = True

    def text(self, now_s: float, severity: int, text: str) -> bool:
        """Remember a STATUSTEXT; True when it is about arming (worth telling the operator)."""
        self.texts.append((now_s, severity, text))
        low = text.lower()
        return severity <= mavlink2.MAV_SEVERITY_WARNING or any(w in low for w in _ARMING_WORDS)

    def reasons(self) -> list[str]:
        """Why it is not ready (empty: ready as far as its telemetry tells)."""
        out = []
        if self.sensors_present is None:
            out.append("no SYS_STATUS yet")
        elif self.sensors_present & PREARM_BIT and not (self.sensors_health or 0) & PREARM_BIT:
            out.append("pre-arm checks failing")
        if self.ekf_flags is not None:
            if self.ekf_flags & EKF_BAD or (self.ekf_flags & EKF_NEEDED) != EKF_NEEDED:
                out.append(f"EKF not ready (flags 0x{self.ekf_flags:x})")
        if not self.home_known:
            out.append("no home position yet")
        return out

    def ready(self) -> bool:
        return not self.reasons()

    def last_refusals(self, since_s: float) -> list[str]:
        return [t for at, sev, t in self.texts if at >= since_s and sev <= 4]
