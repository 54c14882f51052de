name: Fleet preflight
steps:
  - gps: {min_fix: 3d, min_satellites: 8}
  - home: {set: true, max_distance_m: 5}
  - battery: {min_percent: 50}
  - armed: false
