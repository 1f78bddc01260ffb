"""NavSim's PDM-Closed planner (as metric caching configures it), reimplemented on ``SceneInputs`` arrays.

``plan(inputs)`` -> ``ClosedPlan`` (51-state trajectory, centreline, route, drivable map, 15 proposals and their
scores); ``plan_many(scenes)`` the same plans for many scenes, with the IDM unrolling and the simulation batched
across scenes (what metric caching should call). Modules: ``lane_map`` (map-API surface), ``route`` (route correction), ``graph_search`` (BFS, Dijkstra),
``drivable`` (drivable map, starting lane), ``path`` (PDMPath), ``observation`` (forecast), ``proposals`` (IDM
unrolling), ``scoring``, ``planner``. Nothing here imports any other package of this toolkit.
"""

from eval.pdm.closed.config import DEFAULT_CLOSED_CONFIG, ClosedConfig
from eval.pdm.closed.planner import ClosedPlan, plan, plan_many, with_reference

__all__ = ["DEFAULT_CLOSED_CONFIG", "ClosedConfig", "ClosedPlan", "plan", "plan_many", "with_reference"]
