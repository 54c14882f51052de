# rtlctl Return profile: a sensible multicopter (quad) setup.
# Apply with:  rtlctl set-params examples/profiles/default.yaml
# Units: altitudes and distances in metres, delays in seconds, angles in degrees.
format: rtlctl-profile/1
vehicle: mc            # mc | fw | vtol: only used for consistency warnings
description: Quad, open field, 40 m obstacles-clear return altitude
params:
  RTL_RETURN_ALT: 40   # m   climb to at least this before flying home
  RTL_DESCEND_ALT: 15  # m   descend to this over home, then wait RTL_LAND_DELAY
  RTL_LAND_DELAY: 2    # s   hover before landing (-1 = hover forever, never land)
  RTL_MIN_DIST: 10     # m   inside this distance the cone limits the climb
  RTL_CONE_ANG: 45     # deg one of 0, 25, 45, 65, 80, 90
  COM_RC_OVERRIDE: 1   #     bit 0: sticks take over Return (Position mode)
  NAV_LOITER_RAD: 80   # m   loiter circle radius (fixed-wing)
