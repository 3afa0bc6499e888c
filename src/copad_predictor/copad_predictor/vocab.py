"""Categorical vocabularies shared by the data pipeline and the model."""
from copad_dataset.scene import OBJECT_TYPES

#: Agent classes (index = embedding row); unknown strings map to 0 ('UNKNOWN').
AGENT_TYPES = tuple(OBJECT_TYPES)
#: Lane turn directions of the map.
TURN_DIRECTIONS = ('NONE', 'LEFT', 'RIGHT', 'UTURN')
#: Traffic-light state of a lane at the last history step (0 = no light / unknown colour).
LIGHT_STATES = ('UNKNOWN', 'RED', 'YELLOW', 'GREEN')
#: Columns of ``lane_attr`` and their vocabulary sizes.
LANE_ATTRS = (('is_intersection', 2), ('turn_direction', len(TURN_DIRECTIONS)),
              ('has_traffic_control', 2), ('light', len(LIGHT_STATES)))
LANE_ONEHOT_DIM = sum(n for _, n in LANE_ATTRS)


def agent_type_index(name: str) -> int:
    try:
        return AGENT_TYPES.index(str(name).upper())
    except ValueError:
        return 0


def turn_index(name: str) -> int:
    try:
        return TURN_DIRECTIONS.index(str(name).upper())
    except ValueError:
        return 0


def light_index(name: str) -> int:
    try:
        return LIGHT_STATES.index(str(name).upper())
    except ValueError:
        return 0
