"""Geofence geometry in fc's local frame (ENU metres, horizontal only): polygons and circles, inclusion and
exclusion, and the breach rule of PX4's ``Geofence::checkPolygons`` (src/modules/navigator/geofence.cpp): the
vehicle is inside the fence when there is no inclusion area or it is inside at least one, and it is inside no
exclusion area. Altitude plays no part here (PX4's polygons and circles are 2-D; GF_MAX_VER_DIST is the vertical
limit, ``fc.fence``).

Plain Python (no numpy needed, no geodesy: the vertices come converted, ``fc.fence.build_geofence``; no clock).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field


def inside_polygon(vertices_en: Sequence[tuple[float, float]], e: float, n: float) -> bool:
    """Whether (``e``, ``n``) is inside the polygon of ``vertices_en`` ((east, north) pairs in order, at least 3,
    the first not repeated at the end): the crossing-number test PX4 uses (a ray towards +east crosses the
    boundary an odd number of times; a point on an edge may count either way). A plain loop: a fence has few
    vertices, so numpy's cost per call would be most of the work."""
    inside = False
    xj, yj = vertices_en[-1]
    for xi, yi in vertices_en:
        if (yi > n) != (yj > n) and e < (xj - xi) * (n - yi) / (yj - yi) + xi:
            inside = not inside
        xj, yj = xi, yi
    return inside


def inside_circle(centre_en: tuple[float, float], radius_m: float, e: float, n: float) -> bool:
    """Whether (``e``, ``n``) is within ``radius_m`` of ``centre_en`` (the boundary counts as inside)."""
    return (e - centre_en[0]) ** 2 + (n - centre_en[1]) ** 2 <= radius_m * radius_m


@dataclass(frozen=True)
class Polygon:
    vertices_en: tuple[tuple[float, float], ...]  # (east, north) m, at least 3
    inclusion: bool

    def contains(self, e: float, n: float) -> bool:
        return inside_polygon(self.vertices_en, e, n)


@dataclass(frozen=True)
class Circle:
    centre_en: tuple[float, float]
    radius_m: float
    inclusion: bool

    def contains(self, e: float, n: float) -> bool:
        return inside_circle(self.centre_en, self.radius_m, e, n)


@dataclass(frozen=True)
class Geofence:
    """The stored fence's areas in the local frame."""

    areas: tuple[Polygon | Circle, ...] = field(default_factory=tuple)

    @property
    def empty(self) -> bool:
        return not self.areas

    def inside(self, e: float, n: float) -> bool:
        """PX4's rule (module docstring)."""
        had_inclusion = False
        in_inclusion = False
        for area in self.areas:
            if area.inclusion:
                had_inclusion = True
                if not in_inclusion and area.contains(e, n):
                    in_inclusion = True
            elif area.contains(e, n):
                return False
        return in_inclusion or not had_inclusion


__all__ = ["Circle", "Geofence", "Polygon", "inside_circle", "inside_polygon"]
