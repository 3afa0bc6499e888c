"""tools/demo.py's frame accounting: every vehicle frame is predicted or a miss with its reason,
and the latency percentiles count the misses (+inf) as tools/bench_nodes.py does."""
import sys
from pathlib import Path
from types import SimpleNamespace

from copad_testing import load_module

ROOT = Path(__file__).resolve().parents[1]


def _demo():
    return load_module(ROOT / 'tools' / 'demo.py', 'copad_demo')


class _Pred(SimpleNamespace):
    def __len__(self):
        return self.n


def test_every_vehicle_frame_is_predicted_or_a_miss_with_its_reason():
    tools_on_path = sys.path.count(str(ROOT / 'tools'))     # other tests may have put it there
    demo = _demo()
    ms = 1_000_000
    # 10 vehicle frames received at 100 ms steps (stamps 0..9)
    vehicle = {s: 1000 * ms + 100 * ms * s for s in range(10)}
    fused = [SimpleNamespace(stamp_ns=s) for s in (0, 1, 2, 3, 4, 5, 6, 7)]   # 8, 9: none
    preds = [(vehicle[s] + 20 * ms, _Pred(stamp_ns=s, n=0 if s == 0 else 5))
             for s in (0, 1, 2, 3, 4)]                      # 0: empty (first frame)
    preds.append((vehicle[5] + 1500 * ms, _Pred(stamp_ns=5, n=5)))         # 1.5 s late
    preds.append((vehicle[5] + 1600 * ms, _Pred(stamp_ns=5, n=5)))         # a duplicate stamp
    acc = demo.frame_accounting(preds, fused, vehicle)      # 6, 7: fused, never predicted
    assert acc['frames'] == 10 and acc['predicted'] == 5 and acc['misses'] == 5
    assert acc['missed'] == {demo.MISS_NO_FUSED: 2, demo.MISS_NOT_PREDICTED: 2,
                             demo.MISS_LATE: 1}
    assert acc['empty_predictions'] == 1
    assert acc['p50_ms'] == 20.0 and acc['p99_ms'] == 'inf'     # nearest rank: 5th of 10; a miss
    assert acc['predicted_only_p50_ms'] == 20.0
    text = demo.accounting_text('cooperative', acc, {'frames': 8, 'predicted': 6, 'skipped': 2,
                                                     'level': 0})
    assert 'over all 10 vehicle frames' in text and 'p50 20.0 ms, p99 miss' in text
    assert '5 without a prediction: 2: ' in text and 'skipped 2' in text and 'level' not in text
    full = demo.frame_accounting(preds[:5], fused[:5], {s: vehicle[s] for s in range(5)})
    assert full['misses'] == 0 and full['p99_ms'] == 20.0 and full['missed'] == {}
    assert sys.path.count(str(ROOT / 'tools')) == tools_on_path   # loading demo.py added none
