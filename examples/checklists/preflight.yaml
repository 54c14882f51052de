# Before every flight, on the ground, props on, vehicle powered.
#   rtlctl check examples/checklists/preflight.yaml --junit preflight.xml
# Paths (profile:) are relative to this file's folder.
name: Preflight
description: GPS, home, battery, link, Return configuration and return altitude before takeoff
stop_on_fail: false          # run every step, so the crew sees everything that is wrong at once
steps:
  - name: GPS lock
    wait:
      until: {gps: {min_fix: 3d, min_satellites: 8}}
      timeout_s: 60          # a cold GPS may take a while; fail after a minute
  - gps: {min_fix: 3d, min_satellites: 8, max_hdop: 2.0}
  - home: {set: true, max_distance_m: 5}    # home is where the vehicle stands
  - battery: {min_percent: 80}
  - link: {max_heartbeat_age_s: 2, max_loss_percent: 10}
  - name: Return parameters
    params: {profile: ../profiles/default.yaml}   # the vehicle holds this profile (rtlctl diff)
  - return_available: {}     # the autopilot has Return, or rtlctl's offboard fallback can fly it
  - name: Return altitude
    return_altitude: {min_m: 20, max_m: 120, from: [150, 0, 20]}  # a return from 150 m out, 20 m up
  - armed: false
  - name: Props clear
    confirm: "Props clear and the area around the vehicle free?"
