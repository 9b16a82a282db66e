# The paper's scene (ECM-PIO, section 4): a dense 5 km x 5 km city, the Table 2 start/goal pairs
# and the Table 1 optimiser parameters (M = 50, Nc1 = 100, Nc2 = 50, velocity clamp 1.2).
# The paper gives no building heights, speeds or safety distances: the values below are ours.
name: paper-5km
description: ECM-PIO paper, Tables 1-2; pop-up no-fly zone at 60 s as in Fig. 4
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
world:
  bounds: {min_m: [-100, -100, 0], max_m: [5100, 5100, 200]}
  city:
    seed: 2014
    size_m: [5000, 5000]
    block_m: 80
    street_m: 25
    height_m: [20, 180]
    height_spread: 1.0
    density: 0.75
    keep_clear_m: [[0, 0, 50], [0, 1000, 50], [1000, 0, 50], [4900, 5000, 50], [5000, 5000, 50], [5000, 4900, 50]]
  wind_zones:
    - {name: canyon-gust-1, center_m: [1800, 2100], radius_m: 120, safety_m: 60}
    - {name: canyon-gust-2, center_m: [3300, 3000], radius_m: 150, safety_m: 60}
    - {name: rooftop-vortex, center_m: [2600, 4200], radius_m: 100, safety_m: 60}
vehicles:
  - {name: uav1, sysid: 1, start_m: [0, 0, 0], goal_m: [4900, 5000, 50], speed_mps: {min: 10, max: 20},
     range_m: 12000, turn_radius_m: 30}
  - {name: uav2, sysid: 2, start_m: [0, 1000, 0], goal_m: [5000, 5000, 50], speed_mps: {min: 10, max: 20},
     range_m: 12000, turn_radius_m: 30}
  - {name: uav3, sysid: 3, start_m: [1000, 0, 0], goal_m: [5000, 4900, 50], speed_mps: {min: 10, max: 20},
     range_m: 12000, turn_radius_m: 30}
planner:
  algorithm: ecm-pio
  pigeons: 50
  iterations: {geomagnetic: 100, landmark: 50}
  waypoints: 10
  velocity_limit: 1.2
  map_compass_factor: 0.2
  weights: {k1: 1.0, k2: 1.0, k3: 10.0}
  safety_m: {building: 10, wind: 60, no_fly: 10}
  separation_m: 30
  altitude_m: {min: 10, max: 120}
  seed: 1
events:
  - at_s: 60
    add_no_fly_zone: {name: sudden-fire, circle: {center_m: [2300, 2500], radius_m: 250}, floor_m: 0, ceiling_m: 500}
