"""MAVLink 2 signing for a MAVSDK that cannot sign: a relay between MAVSDK and the link.

relay.py signs what MAVSDK sends and lets through only what the key verifies (UDP sockets, or a
serial port via serialport.py); gate.py is where connect_fleet opens it and names signing
errors; clock.py keeps the signing timestamp from ever going back, across restarts;
commands.py is `rtlctl signing setup|status|disable`. The signing itself is rtlctl.base.mavsign.
"""
