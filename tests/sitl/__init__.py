"""The sitl suite (docs/sitl.md): rtlctl against real PX4 and ArduCopter SITL."""
