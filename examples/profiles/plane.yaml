# Fixed-wing: return at 100 m and circle home (PX4's plane airframes default to -1).
format: rtlctl-profile/1
vehicle: fw
params:
  RTL_RETURN_ALT: 100
  RTL_DESCEND_ALT: 80
  RTL_LAND_DELAY: -1   # circle over home until the pilot takes over
  RTL_LOITER_RAD: 100
  NAV_LOITER_RAD: 100
