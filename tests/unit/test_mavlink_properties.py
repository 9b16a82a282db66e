"""Property tests: the codec under arbitrary chunking and garbage, WPL and .plan round trips."""

from __future__ import annotations

import math
from dataclasses import replace

from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.export.qgc_plan import parse_qgc_plan, qgc_plan
from gcs_planner.export.wpl import parse_wpl, wpl_text
from gcs_planner.mavlink.codec import Codec, heartbeat
from gcs_planner.mavlink.items import MissionItem
from gcs_planner.mavlink.verify import items_match
from gcs_planner.world.geodesy import Origin

param = st.one_of(
    st.just(float("nan")), st.floats(-1e4, 1e4, allow_nan=False).map(lambda v: round(v, 6))
)


@st.composite
def mission(draw: st.DrawFn) -> list[MissionItem]:
    n = draw(st.integers(1, 12))
    out = []
    for i in range(n):
        frame = 0 if i == 0 else draw(st.sampled_from([2, 3, 6, 10]))
        glob = frame != 2
        out.append(
            MissionItem(
                seq=i,
                frame=frame,
                command=16 if i == 0 else draw(st.sampled_from([16, 21, 22, 178, 20, 17])),
                current=1 if i == 0 else 0,
                autocontinue=draw(st.integers(0, 1)),
                param1=draw(param),
                param2=draw(param),
                param3=draw(param),
                param4=draw(param),
                x=draw(st.integers(-900_000_000, 900_000_000)) if glob else 0,
                y=draw(st.integers(-1_800_000_000, 1_800_000_000)) if glob else 0,
                z=round(draw(st.floats(-100, 5000)), 3),
            )
        )
    return out


@settings(max_examples=40, deadline=None)
@given(items=mission())
def test_wpl_round_trip(items: list[MissionItem]) -> None:
    back = parse_wpl(wpl_text(items))
    assert back == items


@settings(max_examples=40, deadline=None)
@given(items=mission())
def test_plan_round_trip(items: list[MissionItem]) -> None:
    doc = qgc_plan(items, [], Origin(0.0, 0.0), cruise_speed_mps=5.0, home_lla=(1.0, 2.0, 3.0))
    back, _, _ = parse_qgc_plan(doc)
    expected = [replace(it, seq=it.seq - 1, current=int(it.seq == 1)) for it in items[1:]]
    assert items_match(expected, back, autopilot="px4", skip_home=False) == []
    assert all(
        (math.isnan(a.param4) and math.isnan(b.param4)) or a.param4 == b.param4
        for a, b in zip(expected, back, strict=True)
    )


@settings(max_examples=60, deadline=None)
@given(
    cuts=st.lists(st.integers(0, 10_000), max_size=40),
    # garbage rich in start markers and plausible lengths, the hard case for resynchronisation
    junk=st.lists(
        st.lists(
            st.sampled_from([0xFD, 0xFE, 0x00, 0x09, 0x21, 0xFF]) | st.integers(0, 255), max_size=40
        ).map(bytes),
        min_size=6,
        max_size=6,
    ),
)
def test_codec_any_chunking_with_garbage_before_frames(cuts: list[int], junk: list[bytes]) -> None:
    tx = Codec(1, 1)
    items = [
        MissionItem(i, 6, 16, 0, 1, 0.0, 2.0, 0.0, float("nan"), 473977420 + i, 85455940, 30.0 + i)
        for i in range(5)
    ]
    frames = [tx.encode(heartbeat())] + [tx.encode(it.to_message(255, 190)) for it in items]
    stream = b"".join(j + f for j, f in zip(junk, frames, strict=True))
    rx = Codec()
    got = []
    pos = 0
    for c in sorted({min(c, len(stream)) for c in cuts}) + [len(stream)]:
        got += rx.decode(stream[pos:c])
        pos = c
    assert [m.get_type() for m in got] == ["HEARTBEAT"] + ["MISSION_ITEM_INT"] * 5
    assert [m.seq for m in got[1:]] == list(range(5))
