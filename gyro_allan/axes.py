"""Which IMU axes to analyse: the ``axes`` syntax shared by the CLI and the nodes (numpy-free, light)."""

from __future__ import annotations

from gyro_allan.errors import InputError

AXES = {"x": 0, "y": 1, "z": 2}
QUANTITIES = ("gyro", "accel")


def parse_axes(spec: str) -> list[tuple[str, str]]:
    """'gyro', 'accel', 'all' or a list such as 'x,z' (gyro axes) or 'accel:z' -> [(quantity, axis)]."""
    if spec == "gyro":
        return [("gyro", a) for a in AXES]
    if spec == "accel":
        return [("accel", a) for a in AXES]
    if spec == "all":
        return [("gyro", a) for a in AXES] + [("accel", a) for a in AXES]
    out = []
    for part in str(spec).split(","):
        q, _, a = part.strip().rpartition(":")
        q = q or "gyro"
        if a not in AXES or q not in QUANTITIES:
            raise InputError(f"axes {spec!r} is not an axis list — use gyro, accel, all or a list like x,z or accel:z")
        if (q, a) not in out:
            out.append((q, a))
    return out
