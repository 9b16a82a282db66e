"""Pure decisions about each vehicle, fed typed observations with explicit times (no I/O, no
clock): link liveness and reboots (``liveness``), the flight lifecycle that decides who may be
armed (``lifecycle``), readiness to arm (``readiness``), fence breaches (``breach``), where a
late re-upload rejoins its path (``rejoin``) and when a replanned vehicle may leave its hold
(``hold``). The asyncio daemon feeds them what the registry hears and acts on what they answer."""
