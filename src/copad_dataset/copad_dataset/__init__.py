"""DAIR-V2X-Seq (V2X-Seq-TFD) reader and writer, scene arrays, ROS-free.

Public API (see README.md for the quirk table):
    read_view, load_view, read_traffic_lights, read_hdmap, read_scene, unflip_headings,
    velocity_from_positions, write_view, write_traffic_lights, write_hdmap, write_scene,
    view_csv, traffic_light_csv, map_json, ground_truth_csv, list_scenes,
    DatasetError, RepairReport, and the scene types of :mod:`copad_dataset.scene`.
"""
from .errors import DatasetError, RepairReport
from .layout import ground_truth_csv, list_scenes, map_json, traffic_light_csv, view_csv
from .reader import (load_view, read_hdmap, read_scene, read_traffic_lights, read_view,
                     unflip_headings, velocity_from_positions)
from .scene import (AgentGrid, HDMap, LaneSegmentData, Scene, TrafficLights, ViewTracks)
from .writer import write_hdmap, write_scene, write_traffic_lights, write_view

__all__ = [
    'DatasetError', 'RepairReport', 'ground_truth_csv', 'list_scenes', 'map_json',
    'traffic_light_csv', 'view_csv', 'load_view', 'read_hdmap', 'read_scene',
    'read_traffic_lights', 'read_view', 'unflip_headings', 'velocity_from_positions',
    'AgentGrid', 'HDMap', 'LaneSegmentData', 'Scene', 'TrafficLights', 'ViewTracks',
    'write_hdmap', 'write_scene', 'write_traffic_lights', 'write_view',
]
