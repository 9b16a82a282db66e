# A world read from GeoJSON building footprints (OpenStreetMap conventions: `height` in metres or
# `building:levels`), here a small synthetic downtown extract shipped with the package.
name: downtown-geojson
description: two vehicles across a GeoJSON downtown, plaza to plaza
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
world:
  bounds: {min_m: [-200, -150, 0], max_m: [520, 520, 120]}
  geojson: downtown.geojson
  geojson_default_height_m: 12
  geojson_level_height_m: 3
  no_fly_zones:
    - {name: hospital-pad, circle: {center_m: [150, 420], radius_m: 30}, floor_m: 0, ceiling_m: 120}
vehicles:
  - {name: alpha, sysid: 1, start_m: [0, 0, 0], goal_m: [430, 330, 30], speed_mps: {min: 3, max: 10},
     range_m: 2000, turn_radius_m: 8}
  - {name: bravo, sysid: 2, start_m: [-20, 10, 0], goal_m: [420, 345, 30], speed_mps: {min: 3, max: 10},
     range_m: 2000, turn_radius_m: 8}
planner:
  pigeons: 30
  iterations: {geomagnetic: 60, landmark: 30}
  waypoints: 8
  safety_m: {building: 6, wind: 20, no_fly: 5}
  separation_m: 10
  altitude_m: {min: 10, max: 45}
  seed: 3
