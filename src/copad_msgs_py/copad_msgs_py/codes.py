"""Named constants of copad_msgs and their DAIR-V2X-Seq strings.

The numeric values must equal the constants in ``msg/Track.msg`` etc.; ``test_codes_match_msg``
checks that against the generated interfaces, so the two cannot drift apart.
"""
from __future__ import annotations

import re

import numpy as np

# Track.SOURCE_*
SOURCE_UNKNOWN, SOURCE_VEHICLE, SOURCE_ROADSIDE, SOURCE_FUSED, SOURCE_GROUND_TRUTH = range(5)
SOURCE_NAMES = ('UNKNOWN', 'VEHICLE', 'ROADSIDE', 'FUSED', 'GROUND_TRUTH')

# Track.TYPE_* / SUB_TYPE_* (index = code): the dataset strings, defined once in copad_dataset.
from copad_dataset.scene import OBJECT_TYPES, SUB_TYPES  # noqa: E402,F401
# Track.TAG_*
TAG_OTHERS, TAG_AV, TAG_TARGET_AGENT, TAG_AGENT = range(4)
# LaneSegment.TURN_*
TURN_DIRECTIONS = ('NONE', 'LEFT', 'RIGHT', 'UTURN')
# TrafficLight.COLOR_*
COLORS = ('UNKNOWN', 'RED', 'YELLOW', 'GREEN')

_AGENT_TAG = re.compile(r'^AGENT_(\d+)$')


def _lookup(table: tuple[str, ...], values, what: str, strict: bool) -> np.ndarray:
    index = {name: i for i, name in enumerate(table)}
    values = np.asarray(values, dtype=str)
    uniq, inv = np.unique(np.char.upper(values), return_inverse=True)
    codes = np.empty(len(uniq), dtype=np.uint8)
    for i, u in enumerate(uniq):
        if u not in index and strict:
            raise ValueError(f'unknown {what} {u!r}; known: {", ".join(table)}')
        codes[i] = index.get(u, 0)
    return codes[inv].reshape(values.shape)


def _names(table: tuple[str, ...], codes) -> np.ndarray:
    codes = np.asarray(codes, dtype=np.int64)
    return np.asarray(table, dtype='<U24')[np.where((codes >= 0) & (codes < len(table)), codes, 0)]


def type_codes(names, strict: bool = True) -> np.ndarray:
    """Dataset ``type`` strings -> Track.TYPE_* codes (uint8). Unknown strings raise ValueError,
    or map to TYPE_UNKNOWN with ``strict=False``."""
    return _lookup(OBJECT_TYPES, names, 'object type', strict)


def sub_type_codes(names, strict: bool = True) -> np.ndarray:
    """Dataset ``sub_type`` strings -> Track.SUB_TYPE_* codes (uint8); '' counts as UNKNOWN."""
    names = np.where(np.asarray(names, dtype=str) == '', 'UNKNOWN', np.asarray(names, dtype=str))
    return _lookup(SUB_TYPES, names, 'object sub-type', strict)


def type_names(codes) -> np.ndarray:
    """Track.TYPE_* codes -> dataset strings (out-of-range codes -> 'UNKNOWN')."""
    return _names(OBJECT_TYPES, codes)


def sub_type_names(codes) -> np.ndarray:
    """Track.SUB_TYPE_* codes -> dataset strings (out-of-range codes -> 'UNKNOWN')."""
    return _names(SUB_TYPES, codes)


def color_codes(names) -> np.ndarray:
    """Traffic-light colour strings -> TrafficLight.COLOR_* codes; '' counts as UNKNOWN."""
    names = np.where(np.asarray(names, dtype=str) == '', 'UNKNOWN', np.asarray(names, dtype=str))
    return _lookup(COLORS, names, 'traffic-light colour', True)


def tag_codes(tags, strict: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Dataset ``tag`` strings -> (Track.TAG_* codes, agent_index) as uint8 arrays; with
    ``strict=False`` unknown tags count as OTHERS."""
    tags = np.asarray(tags, dtype=str)
    codes = np.zeros(tags.shape, dtype=np.uint8)
    index = np.zeros(tags.shape, dtype=np.uint8)
    for i, tag in enumerate(tags.ravel()):
        t = tag.upper()
        if t in ('OTHERS', ''):
            continue
        if t == 'AV':
            codes.flat[i] = TAG_AV
        elif t == 'TARGET_AGENT':
            codes.flat[i] = TAG_TARGET_AGENT
        elif (m := _AGENT_TAG.match(t)) and int(m.group(1)) < 256:
            codes.flat[i], index.flat[i] = TAG_AGENT, int(m.group(1))
        elif strict:
            raise ValueError(f'unknown tag {tag!r}; known: OTHERS, AV, TARGET_AGENT, AGENT_<n>')
    return codes, index


def tag_names(codes, agent_index=None) -> np.ndarray:
    """Inverse of :func:`tag_codes`."""
    codes = np.asarray(codes)
    agent_index = np.zeros(codes.shape, np.int64) if agent_index is None else agent_index
    out = np.full(codes.shape, 'OTHERS', dtype='<U24')
    out[codes == TAG_AV] = 'AV'
    out[codes == TAG_TARGET_AGENT] = 'TARGET_AGENT'
    agent = codes == TAG_AGENT
    out[agent] = np.char.add('AGENT_', np.asarray(agent_index)[agent].astype(str))
    return out
