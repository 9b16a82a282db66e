"""PURE sans-IO MAVLink layer: plan -> mission items, transfer and command state machines.

pymavlink is used as the codec only (message classes); no sockets, no clocks here.
"""
