"""The bundled simulated PX4 vehicle (`rtlctl sim`). Never imports rtlctl.cli (nor mavsdk).

    from rtlctl.sim import Simulator, SimConfig
    sim = Simulator(SimConfig(vehicle="mc", gcs_ports=(14540,), speedup=10)).start()
    sim.control("state")   # one JSON line
    sim.stop()
"""

from rtlctl.sim.config import SimConfig
from rtlctl.sim.simulator import Simulator

__all__ = ["SimConfig", "Simulator"]
