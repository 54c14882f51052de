"""MAVLink 2 signing for a MAVSDK that cannot sign: a relay between MAVSDK and the link.

relay.py signs what MAVSDK sends and lets through only what the key verifies; clock.py keeps
the signing timestamp from ever going back, across restarts; commands.py is `rtlctl signing`.
"""
