# After every reconfiguration (new profile, firmware update, airframe change).
#   rtlctl set-params examples/profiles/default.yaml && \
#   rtlctl check examples/checklists/post-config.yaml
name: Post-configuration
description: The vehicle holds the intended Return profile and plans a sane return
stop_on_fail: true           # a wrong profile makes the later steps meaningless
steps:
  - link: {max_heartbeat_age_s: 3}
  - name: Return parameters
    params: {profile: ../profiles/default.yaml}
  - name: Own Return mode
    return_available: {allow_fallback: false}     # after a firmware change: Return must be there
  - name: Return altitude
    return_altitude: {min_m: 15, max_m: 60, from: [200, 0, 10]}   # a return from 200 m out
  - armed: false
