"""copad_testing.matching: wait_for_diagnostics also waits until a node's writer has matched every
subscription the ROS graph shows on its topic (the graph lists a subscription before the writer
has matched it: a predictor started just after the fusion node missed the first fused frames,
tests/test_readme_example.py)."""
from types import SimpleNamespace as NS

from copad_testing.matching import newest_statuses, unmatched

FUSED = '/v2x/fused/tracks'


def _array(*statuses):
    return NS(status=[NS(name=name, values=[NS(key=k, value=v) for k, v in values.items()])
                      for name, values in statuses])


def test_a_writer_behind_the_graph_is_waited_for():
    graph = {FUSED: 2}.get                                 # our collector + the predictor
    early = _array(('copad_fusion: fusion', {f'matched_subscribers.{FUSED}': '1', 'frames': '0'}),
                   ('copad_fusion: vehicle input', {'rate_hz': '0'}))
    assert unmatched([early], ['copad_fusion'], graph) == [
        f'copad_fusion: fusion: {FUSED} matched 1 of 2']
    later = _array(('copad_fusion: fusion', {f'matched_subscribers.{FUSED}': '2'}))
    assert unmatched([early, later], ['copad_fusion'], graph) == []     # the newest status counts
    assert unmatched([later, early], ['copad_fusion'], graph) != []


def test_nodes_without_the_value_and_other_nodes_are_not_waited_for():
    pred = _array(('copad_predictor: prediction', {'frames': '0'}))
    fusion = _array(('copad_fusion: fusion', {f'matched_subscribers.{FUSED}': '0'}))
    assert unmatched([pred], ['copad_predictor'], lambda t: 5) == []
    assert unmatched([fusion], ['copad_predictor'], lambda t: 5) == []     # not asked for
    assert unmatched([fusion], ['copad_fusion'], lambda t: 0) == []        # nobody subscribed
    assert unmatched([_array(('copad_fusion: fusion', {f'matched_subscribers.{FUSED}': 'x'}))],
                     ['copad_fusion'], lambda t: 1) == [f'copad_fusion: fusion: {FUSED} matched '
                                                        '-1 of 1']
    assert set(newest_statuses([pred, fusion], ['copad_'])) == {'copad_predictor: prediction',
                                                                 'copad_fusion: fusion'}
