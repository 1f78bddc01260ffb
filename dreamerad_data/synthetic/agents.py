"""Traffic of a synthetic scene in the road frame: who is where, and how each object moves over the frames.

Roles: at most one object ahead in the ego lane (``lead_const``, ``lead_braking``, ``stopped_vehicle``, the latter
sometimes with a ``lead_queueing`` vehicle closing up on it, ``static_in_lane``), an ``oncoming`` vehicle, an
``adjacent_lane`` vehicle (sometimes behind a slower ``adjacent_queue`` one), a ``cut_in`` from a neighbour lane, a
``cyclist`` along the curb, ``parked`` cars at the curb reaching into the curb lane, a car ``pulling_out`` of the
curb, ``crossing_pedestrian`` / ``sidewalk_pedestrian``, a ``static_on_shoulder`` object, at junctions
``cross_traffic``, ``cross_waiting`` and ``turning`` vehicles on the cross road, ``oncoming_left_turn`` vehicles
crossing the ego's path and ``red_light_runner``s, and a ``follower`` behind the ego. Every vehicle moves
longitudinally by the IDM (``traffic.py``: it follows the vehicle ahead in its lane and stops at its red light):
``lane_traffic.py`` on the road's lanes, ``cross_traffic.py`` at junctions; cyclists and pedestrians follow
prescribed profiles (``roadside.py``). Tracks are sampled at any ``times`` on the 0.1 s grid (t = 0 is the world's
planning frame). Obstacles ahead of the ego are put beyond the ego's stopping distance; an object whose swept box
(over all frames) would overlap an earlier one or the ego's t = 0 box is dropped (``overlaps.py``; crossing
pedestrians are exempt, cut-ins and the path crossers are checked frame by frame).
"""

from __future__ import annotations

import numpy as np

from dreamerad_data.synthetic.config import AgentConfig, JunctionConfig, TrafficConfig
from dreamerad_data.synthetic.cross_traffic import cross_vehicles, path_crossers
from dreamerad_data.synthetic.ego import EgoStart
from dreamerad_data.synthetic.junctions import Junction
from dreamerad_data.synthetic.lane_motion import junction_stop_line
from dreamerad_data.synthetic.lane_traffic import (
    adjacent_vehicles,
    cut_in_vehicle,
    ego_lane_objects,
    follower_vehicle,
    oncoming_vehicle,
    pulling_out_vehicle,
)
from dreamerad_data.synthetic.objects import Box, ObjectTrack, stack_tracks
from dreamerad_data.synthetic.overlaps import boxes_overlap, first_frame, junction_allows, overlap_in_some_frame
from dreamerad_data.synthetic.roads import RoadLayout
from dreamerad_data.synthetic.roadside import (
    crossing_pedestrian,
    cyclist,
    parked_cars,
    shoulder_object,
    sidewalk_pedestrian,
)
from dreamerad_data.synthetic.spawn_context import SpawnContext
from dreamerad_data.synthetic.tracks import RoadFrameTracks
from dreamerad_data.synthetic.traffic import StopLine
from eval.pdm.inputs import BoolArray, FloatArray, VehicleParameters


def sample_agents(
    rng: np.random.Generator,
    layout: RoadLayout,
    ego: EgoStart,
    config: AgentConfig,
    vehicle: VehicleParameters,
    frame_times_s: FloatArray,
    junction: Junction | None = None,
    ego_green: BoolArray | None = None,
    cross_green: BoolArray | None = None,
    junction_config: JunctionConfig | None = None,
    world_frames: np.ndarray | None = None,
    traffic: TrafficConfig = TrafficConfig(),
    ego_axis_open: BoolArray | None = None,
    left_turn_open: bool = True,
    cross_axis_open: BoolArray | None = None,
) -> RoadFrameTracks:
    """Draw every role (see the module docstring) and return their road-frame tracks over ``frame_times_s [T]``.

    ``ego_axis_open`` / ``cross_axis_open: [T] bool`` (over ``frame_times_s``; None without lights) are when the
    ego road's and the cross road's stop lines are open for the IDM traffic; ``left_turn_open`` whether the
    left-turn connectors of the ego axis show green.

    At a junction, ``ego_green`` / ``cross_green: [T] bool`` are the frames each axis may enter the box; objects
    that would stand in the box or park near it are dropped, and moving leads must stop short of a non-green box.
    Every keep/drop decision looks only at ``world_frames`` (a boolean mask over ``frame_times_s``: the world's own
    4 s), so every frame of a world (previous, stage 2) keeps the same objects; ``ego_green`` / ``cross_green`` are
    over those world frames.
    """
    ctx = SpawnContext(rng, layout, ego, config, vehicle, frame_times_s, traffic)
    times = frame_times_s
    ego_half = vehicle.width_m / 2.0 + abs(ego.lateral_offset_m)
    ego_box: Box = (
        ego.s_m - vehicle.rear_length_m,
        ego.s_m + vehicle.front_length_m,
        ego.lane_offset_m - ego_half,
        ego.lane_offset_m + ego_half,
    )
    placed: list[ObjectTrack] = []
    boxes = [ego_box]
    checked: list[ObjectTrack] = []
    decide = slice(None) if world_frames is None else world_frames

    def add(track: ObjectTrack | None, check: bool = True, per_frame: bool = False) -> bool:
        """Place ``track`` unless it breaks a junction rule or overlaps (see the module docstring)."""
        if track is None:
            return False
        box = track.swept_box(decide)
        if junction is not None and not junction_allows(track, box, junction, ego_green, junction_config, decide):
            return False
        clear = config.swept_clearance_m
        if per_frame:
            # Objects crossing paths: frame by frame against every earlier object (their swept boxes are large).
            if boxes_overlap(track.swept_box(first_frame(times)), ego_box, clear) or any(
                overlap_in_some_frame(track, other, decide, clear) for other in checked
            ):
                return False
        elif check and any(boxes_overlap(box, other, clear) for other in boxes):
            return False
        placed.append(track)
        if check:
            boxes.append(box)
            checked.append(track)
        return True

    def stop_line_at(d: float, direction: float) -> StopLine | None:
        return junction_stop_line(layout, junction, ego_axis_open, d, direction)

    ego_line = stop_line_at(ego.lane_offset_m, 1.0)
    ego_lane = [track for track in ego_lane_objects(ctx, ego_line) if add(track)]
    add(oncoming_vehicle(ctx, stop_line_at))
    parked = rng.random() < config.parked_probability
    adjacent_vehicles(ctx, stop_line_at, add)
    add(cut_in_vehicle(ctx, ego_line, ego_lane), per_frame=True)
    add(cyclist(ctx))
    if parked:
        parked_cars(ctx, add)
    add(pulling_out_vehicle(ctx, stop_line_at))
    add(crossing_pedestrian(ctx), check=False)
    add(sidewalk_pedestrian(ctx))
    add(shoulder_object(ctx))

    if junction is not None and cross_green is not None and junction_config is not None:
        for track in cross_vehicles(
            rng, layout, junction, cross_green, cross_axis_open, config, junction_config, times, traffic
        ):
            add(track)
        for track in path_crossers(
            ctx, junction, ego_green, cross_green, junction_config, left_turn_open, ego_axis_open is not None
        ):
            add(track, per_frame=True)

    add(follower_vehicle(ctx, ego_line, decide))
    return stack_tracks(placed, ctx.num_frames)
