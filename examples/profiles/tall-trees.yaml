# Quad flying near a tree line: return high, no cone, land slowly.
format: rtlctl-profile/1
vehicle: mc
params:
  RTL_RETURN_ALT: 60
  RTL_DESCEND_ALT: 20
  RTL_LAND_DELAY: 5
  RTL_CONE_ANG: 0      # no cone: always climb to RTL_RETURN_ALT first
