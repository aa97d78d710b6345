"""The named points of one episode (of one MCP scene id): ``locate`` names them P1, P2, …;
``measure`` and ``top_down_map`` read them."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from think3d.errors import InvalidInputError
from think3d.limits import MAX_NAMED_POINTS, echo
from think3d.scene import Scene
from think3d.spatial import LocatedPoint, Place

__all__ = ["LISTED_PLACES", "PointBook"]


@dataclass
class PointBook:
    """The named points of one episode (of one scene id in MCP), in the order ``locate``
    found them: P1, P2, … At most :data:`~think3d.limits.MAX_NAMED_POINTS` are kept (a long
    MCP session's oldest go first; names are never reused), so that what a map draws and an
    error lists stays bounded."""

    points: list[LocatedPoint] = field(default_factory=list)
    named: int = 0  # points ever named: the next is P{named + 1}

    def next_name(self) -> str:
        return f"P{max(self.named, len(self.points)) + 1}"

    def add(self, point: LocatedPoint) -> None:
        self.named = max(self.named, len(self.points)) + 1
        self.points.append(point)
        del self.points[:-MAX_NAMED_POINTS]

    def place(self, scene: Scene, reference: str) -> Place:
        """The place ``reference`` names: ``"P2"``, a point's label (the latest point with it),
        or ``"camera 3"``.

        Raises:
            InvalidInputError: the name fits nothing (the message lists what does: the
                latest :data:`LISTED_PLACES` points).
        """
        text = reference.strip()
        camera = re.fullmatch(r"(?:camera|cam)\s*#?\s*(\d{1,6})", text, flags=re.IGNORECASE)
        if camera:
            number = int(camera.group(1))
            if not 1 <= number <= scene.num_cameras:
                raise InvalidInputError(
                    f"camera {number} does not exist; cameras are 'camera 1' to "
                    f"'camera {scene.num_cameras}'"
                )
            return Place.of_camera(scene, number)
        for point in self.points:
            if point.point.lower() == text.lower():
                return Place.of_point(point)
        for point in reversed(self.points):
            if point.label is not None and point.label.lower() == text.lower():
                return Place.of_point(point)
        latest = self.points[-LISTED_PLACES:]
        names = [p.point + (f" ({p.label[:40]})" if p.label else "") for p in latest]
        known = ", ".join(names) if names else "none yet (call locate first)"
        if len(self.points) > len(latest):
            known = f"{known} and {len(self.points) - len(latest)} earlier"
        raise InvalidInputError(
            f"unknown place {echo(reference)}: name a located point ({known}) or a camera "
            f"('camera 1' to 'camera {scene.num_cameras}')"
        )


LISTED_PLACES = 10
"""Named points an unknown-place error lists (the latest ones)."""
