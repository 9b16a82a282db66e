"""A simulated vehicle fed hostile but well-formed MAVLink never crashes and never goes NaN."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from vehicles_sim.codec import Codec
from vehicles_sim.runner import SimConfig, Simulation, SimVehicleSpec

NASTY = st.sampled_from(
    [0.0, 1.0, -1.0, 3.0, 4.0, 129.0, 1e30, -1e30, math.nan, math.inf, -math.inf, 65535.0]
)
COMMANDS = st.sampled_from(
    [16, 20, 21, 22, 176, 178, 192, 224, 300, 400, 410, 511, 512, 520, 31000]
)


def make_messages(draw: st.DrawFn) -> list[mav.MAVLink_message]:
    out: list[mav.MAVLink_message] = []
    for _ in range(draw(st.integers(5, 25))):
        p = [draw(NASTY) for _ in range(7)]
        kind = draw(st.integers(0, 9))
        if kind == 0:
            out.append(mav.MAVLink_command_long_message(1, 1, draw(COMMANDS), 0, *p))
        elif kind == 1:
            xy = draw(st.sampled_from([0, 2**31 - 1, -(2**31), 473977420]))
            out.append(
                mav.MAVLink_command_int_message(
                    1, 1, draw(st.integers(0, 11)), draw(COMMANDS), 0, 0, *p[:4], xy, xy, p[6]
                )
            )
        elif kind == 2:
            out.append(
                mav.MAVLink_set_mode_message(
                    1, draw(st.integers(0, 255)), draw(st.integers(0, 2**32 - 1))
                )
            )
        elif kind == 3:
            out.append(mav.MAVLink_mission_set_current_message(1, 1, draw(st.integers(0, 65535))))
        elif kind == 4:
            out.append(
                mav.MAVLink_param_set_message(
                    1, 1, draw(st.sampled_from([b"FENCE_ENABLE", b"WPNAV_SPEED", b"X"])), p[0], 9
                )
            )
        elif kind == 5:
            out.append(
                mav.MAVLink_param_request_read_message(1, 1, b"NOPE", draw(st.integers(-1, 500)))
            )
        elif kind == 6:
            out.append(
                mav.MAVLink_mission_count_message(
                    1, 1, draw(st.integers(0, 5)), draw(st.sampled_from([0, 1, 2, 7]))
                )
            )
        elif kind == 7:
            seq = draw(st.integers(0, 5))
            cmd = draw(st.sampled_from([16, 19, 21, 22, 178, 5001, 5003]))
            out.append(
                mav.MAVLink_mission_item_message(
                    1,
                    1,
                    seq,
                    draw(st.sampled_from([0, 3, 6, 1])),
                    cmd,
                    0,
                    1,
                    *p[:4],
                    p[4],
                    p[5],
                    p[6],
                    draw(st.sampled_from([0, 1])),
                )
            )
        elif kind == 8:
            out.append(
                mav.MAVLink_set_position_target_global_int_message(
                    0, 1, 1, 6, 0, 473977420, 85455940, p[0], 0, 0, 0, 0, 0, 0, 0, 0
                )
            )
        else:
            out.append(
                mav.MAVLink_mission_request_int_message(
                    1, 1, draw(st.integers(0, 9)), draw(st.sampled_from([0, 1, 2]))
                )
            )
    return out


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_hostile_messages_do_not_crash_or_poison_the_state(data: st.DataObject) -> None:
    sim = Simulation(
        SimConfig(
            47.397742,
            8.545594,
            488.0,
            [SimVehicleSpec(1, (0.0, 0.0, 0.0))],
            gcs_port=0,
            lockstep=True,
        )
    )
    v = sim._make_vehicle(0, sim.cfg.vehicles[0])
    sim.vehicles[1] = v
    sim._refresh_kinematics()
    gcs = Codec(255, 190)
    vehicle_codec = Codec(1)
    msgs = data.draw(st.composite(make_messages)())
    handled = 0
    for msg in msgs:
        for decoded in vehicle_codec.decode(gcs.encode(msg)):
            v.handle(decoded, ("127.0.0.1", 1))
            handled += 1
        sim.step(3)
        sim._refresh_kinematics()
        for msg_id in (33, 1, 42, 162, 242, 245, 74, 30):
            v.build(msg_id)
    assert np.all(np.isfinite(sim.fleet.pos_m)) and np.all(np.isfinite(sim.fleet.vel_mps))
    snap = sim.snapshot()[1]
    assert math.isfinite(snap["speed_setpoint_mps"])
    # hostile values, but well-formed frames: every one decodes and reaches the handlers
    assert handled == len(msgs) and vehicle_codec.bad_frames == 0
