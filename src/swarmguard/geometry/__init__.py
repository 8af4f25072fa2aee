"""Geometry of the deployment task: convex polygons, bounded Voronoi cells, centroids,
density-weighted centroids, closest boundary points, Delaunay triangles and containment.

Everything is batched: cells and centroids for all robots of many runs at once.
"""

from __future__ import annotations

from swarmguard.geometry.polygon import (
    ConvexPolygon,
    closest_points_on_segments,
    convex_hull_polygon,
    delaunay_triangles,
    pad_polygons,
    points_in_polygons,
    polygon_area_centroid,
)
from swarmguard.geometry.voronoi import (
    Cells,
    cell_centroids,
    cell_second_moments,
    coverage_cost,
    nearest_other_distances,
    nearest_site_owns,
    voronoi_cells,
)
from swarmguard.geometry.weighted import WeibullDensity, weighted_centroids

__all__ = [
    "Cells",
    "ConvexPolygon",
    "WeibullDensity",
    "cell_centroids",
    "cell_second_moments",
    "closest_points_on_segments",
    "convex_hull_polygon",
    "coverage_cost",
    "delaunay_triangles",
    "nearest_other_distances",
    "nearest_site_owns",
    "pad_polygons",
    "points_in_polygons",
    "polygon_area_centroid",
    "voronoi_cells",
    "weighted_centroids",
]
