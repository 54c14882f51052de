"""rtlctl: upload, trigger, watch and (when the autopilot cannot) fly PX4's Return mode."""

__version__ = "0.1.0"
