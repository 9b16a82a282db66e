# A large fleet as a team sweep: 50 vehicles on parallel street lanes across a 5 km seeded city
# (gcs_planner.sweep.families.city_mission), whole cooperative plans over 3 seeds. Each cell is a
# whole plan (about a minute and a half on one core); the cells run in parallel on Ray.
name: fleet
kind: team
scenarios:
  - {name: city-5km-50, city: {variant: base, size_m: 5000, vehicles: 50}}
seeds: [1, 2, 3]
methods: [ecm-pio]
