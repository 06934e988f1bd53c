"""One builder for the station: simulation or hardware from the same scenario, with the same port names."""

from __future__ import annotations

from dexgrasp_system.station.scenario import Scenario


def make_station(scenario: Scenario, meshcat=None, lcm=None):
    """The simulated station when ``scenario.hardware`` is None, else the hardware interface.

    ``meshcat`` (optional) receives the simulation's live view; the hardware interface has no scene
    to draw and ignores it. ``lcm`` (a DrakeLcmInterface, e.g. ``DrakeLcm(scenario.hardware.lcm_url)``
    on the robot, ``DrakeLcm("memq://")`` in tests) is required for hardware and unused in simulation.
    Returns a SimStation or a HardwareStation; both have ``.diagram`` and ``.X_WC``.
    """
    if scenario.hardware is None:
        from dexgrasp_system.station.sim_station import make_sim_station

        return make_sim_station(scenario, meshcat)
    if lcm is None:
        raise ValueError("the scenario has a `hardware:` section, so make_station needs an LCM instance: "
                         "pass lcm=DrakeLcm(scenario.hardware.lcm_url) on the robot (or DrakeLcm('memq://') "
                         "in tests), or remove `hardware:` to simulate")
    from dexgrasp_system.station.hardware_station import make_hardware_station

    return make_hardware_station(scenario, lcm)
