# bench/paper.py's "reference" and "optimisers" suites as a sweep (20 seeds x 9 scenarios x 7
# methods over 12 benchmarked vehicles: 1680 cells + 12 reference bounds): the same cells
# (scenario, method, vehicle, seed 1000 + k), the same optimisers at ECM-PIO's evaluation budget
# (bench/baselines.py), so the same costs and lengths per cell as bench/paper.py's runs.jsonl.
# The baselines need pymoo and cma (pip install -e '.[baselines]'); without them those cells fail
# and are listed in errors.csv.
#
#   gcs-planner sweep sweeps/paper.yaml --out bench/out/sweep-paper            # Ray local
#   gcs-planner sweep sweeps/paper.yaml --out bench/out/sweep-paper --ray HOST:6379
name: paper
description: >
  ECM-PIO against its baselines at equal evaluation budgets, each benchmarked vehicle planned
  alone (bench/paper.py --only reference,optimisers).
kind: vehicle
scenarios:
  - {name: paper-uav1, mission: paper, vehicles: first}
  - {mission: small}
  - {mission: downtown}
  - {name: city-base, city: {variant: base}, vehicles: first}
  - {name: city-dense, city: {variant: dense}, vehicles: first}
  - {name: city-sparse, city: {variant: sparse}, vehicles: first}
  - {name: city-towers, city: {variant: towers}, vehicles: first}
  - {name: city-narrow, city: {variant: narrow}, vehicles: first}
  - {name: city-wide, city: {variant: wide}, vehicles: first}
seeds: {first: 1000, count: 20}
methods: [ecm-pio, pio, pso, de, ga, cma-es, random]
methods_from: ../bench/baselines.py
reference: {levels: 4}
baseline: ecm-pio
