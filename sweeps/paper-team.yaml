# bench/paper.py's "team" suite as a sweep: the paper's three UAVs planned together (Table 3)
# with ECM-PIO, classic PIO at ECM-PIO's budget, and ECM-PIO with separation_pick "shortest",
# seeds 1-10 (bench/paper.py --only team).
name: paper-team
kind: team
scenarios:
  - {mission: paper}
seeds: {first: 1, count: 10}
methods: [ecm-pio, pio, ecm-pio+shortest]
methods_from: ../bench/baselines.py
