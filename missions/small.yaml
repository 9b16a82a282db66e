# Small, fast mission: three vehicles across a 1 km seeded city. Used by the tests and the demo.
name: small-city
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
world:
  bounds: {min_m: [-100, -100, 0], max_m: [1100, 1100, 150]}
  city:
    seed: 7
    size_m: [1000, 1000]
    block_m: 90
    street_m: 30
    height_m: [20, 100]
    density: 0.6
    keep_clear_m: [[0, 0, 40], [0, 200, 40], [200, 0, 40], [950, 1000, 40], [1000, 950, 40], [1000, 1000, 40]]
  wind_zones:
    - {name: gusts, center_m: [500, 520], radius_m: 35, safety_m: 30}
vehicles:
  - {name: uav1, sysid: 1, start_m: [0, 0, 0], goal_m: [950, 1000, 40], speed_mps: {min: 4, max: 12},
     range_m: 4000, turn_radius_m: 15}
  - {name: uav2, sysid: 2, start_m: [0, 200, 0], goal_m: [1000, 1000, 40], speed_mps: {min: 4, max: 12},
     range_m: 4000, turn_radius_m: 15}
  - {name: uav3, sysid: 3, start_m: [200, 0, 0], goal_m: [1000, 950, 40], speed_mps: {min: 4, max: 12},
     range_m: 4000, turn_radius_m: 15}
planner:
  algorithm: ecm-pio
  pigeons: 30
  iterations: {geomagnetic: 60, landmark: 30}
  waypoints: 8
  weights: {k1: 1.0, k2: 1.0, k3: 10.0}
  safety_m: {building: 8, wind: 30, no_fly: 5}
  separation_m: 15
  altitude_m: {min: 10, max: 70}
  seed: 1
events:
  # the paper's Fig. 4: a no-fly zone pops up across the paths while the team flies
  - at_s: 40
    add_no_fly_zone: {name: fire, circle: {center_m: [620, 640], radius_m: 60}, floor_m: 0, ceiling_m: 400}
