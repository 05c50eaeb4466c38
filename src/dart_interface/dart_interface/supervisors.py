"""The registry of teleop supervisor sources: Python entry points, so no package imports another.

A package offers a source by naming a class in its setup.py:

    entry_points={"dart_interface.supervisors": ["algorithmic = hsr_sim.supervisor:ExpertSource"]}

The teleop node builds the chosen one as `Source(node, publish)`: the source subscribes to what
it reads on `node` and calls `publish(stamp, action)` with each clean label [vx, vy, wz],
stamped like the observation it answers. Only the chosen source is imported, so a keyboard
session never loads the simulator, and a real-robot user registers their own expert the same
way without editing the teleop.
"""

import importlib.metadata

from dart_interface.names import SUPERVISOR_GROUP

__all__ = ["SupervisorError", "load_supervisor", "supervisor_names"]


class SupervisorError(ValueError):
    """No such source, a source registered twice, or one that cannot be imported."""


def _entry_points() -> dict:
    found = {}
    for entry in importlib.metadata.entry_points(group=SUPERVISOR_GROUP):
        if entry.name in found and found[entry.name].value != entry.value:
            raise SupervisorError(
                f"supervisor source {entry.name!r} is registered twice: "
                f"{found[entry.name].value} and {entry.value}"
            )
        found[entry.name] = entry
    return found


def supervisor_names() -> list[str]:
    """The registered source names, without importing any of them."""
    return sorted(_entry_points())


def load_supervisor(name: str):
    """The source class registered as `name`."""
    entries = _entry_points()
    if name not in entries:
        raise SupervisorError(f"source must be one of {sorted(entries)}; got {name!r}")
    try:
        return entries[name].load()
    except (ImportError, AttributeError) as err:
        raise SupervisorError(f"source {name!r} ({entries[name].value}) cannot be loaded: "
                              f"{err}") from err  # fmt: skip
