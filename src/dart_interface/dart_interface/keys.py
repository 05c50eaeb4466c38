"""The episode keys every supervisor source shares, whatever the device.

A source (keyboard, joystick, browser console, simulated human) turns its own buttons into one
of these names and hands it to the teleop node, which carries it out; the console's buttons
publish the same names on `dart/operator/key` (std_msgs/String), so they work with any source.

    next     end the current episode (if running) and start the next one
    discard  move the current (or last) episode to discarded/ and re-record its start
    pause    toggle: while paused the robot gets zero labels and the recorder writes nothing
    quit     zero label, then the teleop exits (the session command ends the session)
"""

EPISODE_KEYS = ("next", "discard", "pause", "quit")
DESCRIPTIONS = {
    "next": "next episode",
    "discard": "discard this episode and re-record its start",
    "pause": "pause / resume (robot stopped, nothing recorded)",
    "quit": "stop the robot and end the session",
}

__all__ = ["DESCRIPTIONS", "EPISODE_KEYS", "check_key"]


def check_key(key: str) -> str:
    """`key` if it is an episode key; ValueError naming the field and the expected values."""
    if key not in EPISODE_KEYS:
        raise ValueError(f"episode key must be one of {list(EPISODE_KEYS)}; got {key!r}")
    return key
