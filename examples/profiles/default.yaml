# rtlctl Return profile: a sensible multicopter (quad) setup, for PX4 and ArduCopter alike.
# Apply with:  rtlctl set-params examples/profiles/default.yaml
# Units: altitudes and distances in metres, delays in seconds, angles in degrees.
# `params:` holds rtlctl's neutral keys, written to each autopilot in its own names and units;
# `px4:` and `ardupilot:` hold what only that autopilot has (ignored on the other).
format: rtlctl-profile/1
vehicle: mc            # mc | fw | vtol: only used for consistency warnings
description: Quad, open field, 40 m obstacles-clear return altitude
params:
  return_alt_m: 40     # m   climb to at least this before flying home (PX4 RTL_RETURN_ALT,
                       #     ArduCopter RTL_ALT 4000 cm)
  land_delay_s: 2      # s   wait over home before landing (PX4 RTL_LAND_DELAY, -1 = hover
                       #     forever; ArduCopter RTL_LOIT_TIME 2000 ms)
px4:
  RTL_DESCEND_ALT: 15  # m   descend to this over home, then wait RTL_LAND_DELAY
  RTL_MIN_DIST: 10     # m   inside this distance the cone limits the climb
  RTL_CONE_ANG: 45     # deg one of 0, 25, 45, 65, 80, 90
  COM_RC_OVERRIDE: 1   #     bit 0: sticks take over Return (Position mode)
  NAV_LOITER_RAD: 80   # m   loiter circle radius (fixed-wing)
ardupilot:
  final_alt_m: 0       # m   RTL_ALT_FINAL: 0 = land and disarm (above 0: hover there)
  climb_min_m: 0       # m   RTL_CLIMB_MIN: climb at least this much first
  cone_slope: 3        #     RTL_CONE_SLOPE: the cone above home (0 = off)
