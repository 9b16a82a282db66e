"""The small ArduCopter-like parameter set each simulated vehicle serves (pure).

Ground stations read parameters on connect (MAVProxy, QGroundControl) and some behaviour is
driven by them (fence enable/action/altitude, waypoint speed and radius, RTL altitude). Units
follow ArduCopter: WPNAV_* and RTL_ALT in centimetres (per second). Parameters survive a
simulated reboot; everything else is reset.
"""

from __future__ import annotations

from dataclasses import dataclass

# MAV_PARAM_TYPE
PARAM_INT8 = 2
PARAM_INT32 = 6
PARAM_REAL32 = 9

FENCE_ACTIONS = {"report": 0, "rtl": 1, "land": 2, "brake": 4}


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    ptype: int


def default_specs(
    sysid: int,
    speed_max_mps: float,
    fence_action: str,
    *,
    climb_rate_mps: float = 2.5,
    descent_rate_mps: float = 1.5,
) -> list[ParamSpec]:
    """The parameters a vehicle answers with. WPNAV_SPEED and WPNAV_SPEED_UP/DN say what this
    vehicle really flies (its top speed and its climb and descent rates; ArduCopter's defaults
    are 2.5 and 1.5 m/s), as a ground station reading them must be able to rely on."""
    action = FENCE_ACTIONS.get(fence_action)
    if action is None:
        raise ValueError(
            f"fence_action must be one of {sorted(FENCE_ACTIONS)}, not {fence_action!r}"
        )
    return [
        ParamSpec("SYSID_THISMAV", float(sysid), PARAM_INT32),
        ParamSpec("SYSID_MYGCS", 255.0, PARAM_INT32),
        ParamSpec("FRAME_CLASS", 1.0, PARAM_INT8),
        ParamSpec("FENCE_ENABLE", 0.0, PARAM_INT8),
        ParamSpec("FENCE_TYPE", 5.0, PARAM_INT8),
        ParamSpec("FENCE_ACTION", float(action), PARAM_INT8),
        ParamSpec("FENCE_ALT_MAX", 100.0, PARAM_REAL32),
        ParamSpec("FENCE_MARGIN", 2.0, PARAM_REAL32),
        ParamSpec("WPNAV_SPEED", round(speed_max_mps * 100.0), PARAM_REAL32),
        ParamSpec("WPNAV_RADIUS", 200.0, PARAM_REAL32),
        ParamSpec("WPNAV_SPEED_UP", round(climb_rate_mps * 100.0), PARAM_REAL32),
        ParamSpec("WPNAV_SPEED_DN", round(descent_rate_mps * 100.0), PARAM_REAL32),
        ParamSpec("WP_YAW_BEHAVIOR", 2.0, PARAM_INT8),
        ParamSpec("RTL_ALT", 1500.0, PARAM_INT32),
        ParamSpec("LAND_SPEED", 50.0, PARAM_INT32),
        ParamSpec("AUTO_OPTIONS", 0.0, PARAM_INT32),
        ParamSpec("DISARM_DELAY", 10.0, PARAM_INT8),
        ParamSpec("MIS_TOTAL", 0.0, PARAM_INT32),
        ParamSpec("GF_ACTION", 0.0, PARAM_INT32),  # PX4's fence switch (a PX4 personality)
        # PX4's mission climb and descent limits (m/s; a PX4 personality flies these)
        ParamSpec("MPC_Z_VEL_MAX_UP", climb_rate_mps, PARAM_REAL32),
        ParamSpec("MPC_Z_VEL_MAX_DN", descent_rate_mps, PARAM_REAL32),
    ]


class Params:
    """Name -> value with a fixed order (PARAM_VALUE carries the index) and MAVLink types."""

    def __init__(self, specs: list[ParamSpec]) -> None:
        self._specs = list(specs)
        self._index = {s.name: i for i, s in enumerate(self._specs)}
        self._values = {s.name: s.default for s in self._specs}
        self.revision = 0  # grows with every stored value: readers cache what they derive

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get(self, name: str, default: float = 0.0) -> float:
        return self._values.get(name, default)

    def set(self, name: str, value: float) -> bool:
        """Store a value (integers are rounded); False for an unknown name."""
        if name not in self._values:
            return False
        spec = self._specs[self._index[name]]
        self._values[name] = float(round(value)) if spec.ptype != PARAM_REAL32 else float(value)
        self.revision += 1
        return True

    def index(self, name: str) -> int:
        return self._index[name]

    def by_index(self, i: int) -> ParamSpec | None:
        return self._specs[i] if 0 <= i < len(self._specs) else None

    def ptype(self, name: str) -> int:
        return self._specs[self._index[name]].ptype

    def __len__(self) -> int:
        return len(self._specs)

    def names(self) -> list[str]:
        return [s.name for s in self._specs]
