"""`connect()` and `connect_fleet()`: the link is opened before MAVSDK loads.

Loading MAVSDK and rtlctl's vehicle modules takes about a tenth of a second, as long again as
the listen that must precede the first command (rtlctl.vehicle.fleet: a second vehicle streaming
on the link has been heard). On a relayed link (UDP, serial: every one a crew flies on) the port
is bound first, so the kernel keeps what the vehicles send while MAVSDK loads and the listen
counts from the bind: `rtlctl return` is ready to send that much sooner (issue 17). A light
module on purpose: nothing here imports MAVSDK before the port is bound.
"""

from __future__ import annotations

import asyncio
import importlib
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import TYPE_CHECKING

from rtlctl.base.errors import UsageError
from rtlctl.base.selection import Selection, id_list
from rtlctl.base.signingkey import active
from rtlctl.vehicle.signing.gate import open_relay
from rtlctl.vehicle.urls import validate_connection_url

if TYPE_CHECKING:
    from rtlctl.vehicle.connection import Vehicle
    from rtlctl.vehicle.fleet import Fleet


@asynccontextmanager
async def connect_fleet(
    url: str, timeout_s: float = 10.0, selection: Selection | None = None,
    *, step_aside: bool = True, stragglers: bool = False,
) -> AsyncIterator[Fleet]:
    """Open `url`, find every autopilot on it, and yield the selected ones as a Fleet.

    `stragglers=True` (`return --all --yes`: the trigger at the speed of the link) chooses
    --all on evidence, as for one vehicle, instead of after a whole heartbeat period; whoever is
    first heard in the rest of that period comes from `Fleet.stragglers()`.

    `step_aside=False` keeps the relay in the path (`return`): handing the port to MAVSDK waits
    for the vehicle's next message, and nothing may stand between the crew and the trigger.

    Raises UsageError (exit 2) for a malformed URL or several vehicles without --sysid/--all,
    NoVehicleError (exit 3) when nobody (or a wanted --sysid) answers within `timeout_s`, and
    DuplicateSourceError (exit 3) when a chosen system id is claimed by two sources. Nothing but
    read-only requests (REQUEST_MESSAGE, and MAVSDK's own) is sent to any vehicle before this
    returns. Always shuts MAVSDK down on the way out.
    """
    url = validate_connection_url(url)
    relay = await open_relay(url, active())
    try:
        # MAVSDK loads on a thread while the loop drains the relay: the frames it passes on
        # are timed as they come (rtlctl.vehicle.fleet counts the listen from them).
        fleet = await asyncio.to_thread(importlib.import_module, "rtlctl.vehicle.fleet")
        open_fleet = fleet.open_fleet
        async with open_fleet(url, timeout_s, selection or Selection(), relay,
                              step_aside=step_aside, stragglers=stragglers) as fleet:
            yield fleet
    finally:
        if relay is not None:
            relay[0].close()


@asynccontextmanager
async def connect(
    url: str, timeout_s: float = 10.0, selection: Selection | None = None,
    *, step_aside: bool = True,
) -> AsyncIterator[Vehicle]:
    """Connect to the one autopilot on `url` (or the one `selection` names among several);
    always shuts MAVSDK down on the way out. A fleet is `connect_fleet` above.

    Raises UsageError (exit 2) for a malformed URL before anything is opened, or when several
    vehicles answer (or are selected) for this one-vehicle command; NoVehicleError (exit 3) when
    no autopilot (or not the selected one) is heard within `timeout_s`, or two sources claim its
    system id.
    """
    async with connect_fleet(url, timeout_s, selection, step_aside=step_aside) as fleet:
        if len(fleet.vehicles) != 1:
            raise UsageError(
                f"this command works on one vehicle at a time and {len(fleet.vehicles)} are "
                f"selected (system ids {id_list(fleet.sysids)}): pick one with --sysid N"
            )
        yield fleet.vehicles[0]
