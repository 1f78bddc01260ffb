"""nuPlan GeoPackage maps without nuplan-devkit: GeoPackage reader, map API, NavSim's drivable map."""

from dreamerad_data.maps.drivable import (
    NAVSIM_MAP_RADIUS_M,
    drivable_map,
    ego_center_xy,
    polygons_from_shapely,
    proximal_ids,
)
from dreamerad_data.maps.gpkg import GeoPackage, GeoPackageError
from dreamerad_data.maps.lane_graph import lane_graph
from dreamerad_data.maps.nuplan_map import (
    DEFAULT_MAP_VERSION,
    MAP_LOCATIONS,
    MapError,
    NuPlanMap,
    NuPlanMaps,
    read_nuplan_map,
)

__all__ = [
    "DEFAULT_MAP_VERSION",
    "MAP_LOCATIONS",
    "NAVSIM_MAP_RADIUS_M",
    "GeoPackage",
    "GeoPackageError",
    "MapError",
    "NuPlanMap",
    "NuPlanMaps",
    "drivable_map",
    "ego_center_xy",
    "lane_graph",
    "polygons_from_shapely",
    "proximal_ids",
    "read_nuplan_map",
]
