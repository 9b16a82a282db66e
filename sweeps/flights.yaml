# The planned missions flown: small.yaml's three vehicles planned (ECM-PIO and PIO, 5 seeds), each
# plan flown by the daemon against vehicles_sim in the sweep's worker at 20x, with 0, 10 and 20 %
# link loss both ways; flown clearance / separation from telemetry and the arrival spread per run
# (about 20-40 s a cell on one core).
#
#   gcs-planner sweep sweeps/flights.yaml --out bench/out/sweep-flights
name: flights
kind: flight
scenarios:
  - {mission: small}
seeds: {first: 1, count: 5}
methods: [ecm-pio, pio]
flight: {speedup: 20, loss: [0, 0.1, 0.2]}
