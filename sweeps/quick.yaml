# A smoke sweep, about a minute on 2 cores: small.yaml's three vehicles, 3 seeds, ECM-PIO vs PIO,
# two swarm sizes, reference bounds (bench/paper.py --quick --only reference,optimisers, trimmed).
name: quick
scenarios:
  - {mission: small}
seeds: {first: 1000, count: 3}
methods: [ecm-pio, pio]
settings:
  pigeons: [15, 30]
reference: {levels: 2}
