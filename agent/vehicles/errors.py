"""The link's exceptions (agent/vehicles/link.py raises them, agent/vehicles/link.py re-exports them).

Apart from the link so that what raises them before any wire code is loaded — agent/vehicles/spawn.py,
which agent-fly --spawn uses to start its vehicles before its own imports — need not import the
wire format and pymavlink first (~0.1 s on the slow VM, during which the vehicles could be starting).
"""


class LinkError(RuntimeError):
    """A problem on the link to the vehicle, phrased for the user."""


class LinkLost(LinkError):
    """The vehicle stopped answering (every retry of a request timed out)."""


class VehicleRestarted(LinkError):
    """The vehicle is not the one we were flying: its sim time went back or it booted again."""


class VehicleDisarmed(LinkError):
    """The vehicle is disarmed (crash, a ground station's disarm): it will not step until reset."""


class CommandDenied(LinkError):
    """The vehicle answered a command with something other than ACCEPTED."""
