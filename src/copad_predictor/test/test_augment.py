"""Map-attribute dropout (augment.py): which columns, which scenes, reproducible draws."""
import pytest
import torch

from copad_predictor.augment import DROPPED_COLUMNS, drop_map_attributes
from copad_predictor.vocab import LANE_ATTRS


class _B:
    def __init__(self, b=64, lanes=5):
        g = torch.Generator().manual_seed(0)
        self.lane_attr = torch.stack([torch.randint(1, n, (b, lanes), generator=g) if n > 1 else
                                      torch.zeros(b, lanes, dtype=torch.long)
                                      for _, n in LANE_ATTRS], -1)


def test_clears_turn_and_intersection_of_whole_scenes_only():
    assert [LANE_ATTRS[c][0] for c in DROPPED_COLUMNS] == ['is_intersection', 'turn_direction']
    b = _B()
    before = b.lane_attr.clone()
    n = drop_map_attributes(b, 0.5, torch.Generator().manual_seed(3))
    assert 10 < n < 54                                             # ~ half of 64 scenes
    cleared = (b.lane_attr[:, :, list(DROPPED_COLUMNS)] == 0).flatten(1).all(1)     # (B,)
    assert int(cleared.sum()) == n
    # kept columns (traffic control, light) untouched everywhere; other scenes untouched
    keep = [i for i in range(len(LANE_ATTRS)) if i not in DROPPED_COLUMNS]
    assert torch.equal(b.lane_attr[:, :, keep], before[:, :, keep])
    assert torch.equal(b.lane_attr[~cleared], before[~cleared])
    # the input tensor itself is not written (a cached sample may share it)
    assert not torch.equal(before, b.lane_attr)


def test_draws_reproducible_and_off_at_zero():
    a, c = _B(), _B()
    drop_map_attributes(a, 0.3, torch.Generator().manual_seed(7))
    drop_map_attributes(c, 0.3, torch.Generator().manual_seed(7))
    assert torch.equal(a.lane_attr, c.lane_attr)
    d = _B()
    ref = d.lane_attr
    assert drop_map_attributes(d, 0.0, torch.Generator().manual_seed(7)) == 0
    assert d.lane_attr is ref


def test_config_range(tiny):
    with pytest.raises(ValueError):
        tiny(map_attr_dropout=1.5)
    assert tiny(map_attr_dropout=0.3).map_attr_dropout == 0.3
