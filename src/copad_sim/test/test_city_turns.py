"""More turning trips at the recorded city junction (issue 22 item 3): straight trips through the
junction are turned there with city.CITY_TURN_BOOST (simulate._boost_turn), on by the old
destination or a random walk out of the recorded area; the vehicles then turn in the record."""
import numpy as np

from copad_sim import city, generate, simulate
from copad_sim.generate import GenerateConfig, RunTask

KEY = 'pasubio/4'     # signalised; straight trips with turning links on its arms (16 of 61 turned)


def _record(monkeypatch, boost):
    monkeypatch.setattr(city, 'CITY_TURN_BOOST', boost)
    got = []
    orig = simulate._record

    def keep(*a, **kw):
        got.append(orig(*a, **kw))
        return got[-1]

    monkeypatch.setattr(simulate, '_record', keep)
    cfg = GenerateConfig(seed=5, profile='city', junctions=(KEY,), windows_per_run=3)
    scenes = generate.simulate_run(RunTask('val', 0, 3), cfg)
    return got[0], scenes


def _through(rec, aid, centre):
    """(heading change [rad], passed through the junction): passed = came within 15 m of its
    centre and left it again by 10 m (the run ends while many boosted vehicles still queue)."""
    rows = rec.row_agent == int(np.nonzero(rec.agent_id == aid)[0][0])
    d = np.linalg.norm(rec.row_xy[rows] - centre, axis=1)
    th = rec.row_heading[rows]
    change = abs((th[-1] - th[0] + np.pi) % (2 * np.pi) - np.pi)
    return change, bool(d.min() < 15.0 and d[-1] > d.min() + 10.0)


def test_boost_turns_straight_trips_and_they_turn(monkeypatch):
    centre = np.array(city.get_city_junction(KEY).xy)
    base, _ = _record(monkeypatch, 0.0)
    assert base.turned == ()
    rec, scenes = _record(monkeypatch, 1.0)
    assert len(rec.turned) >= 5
    assert scenes, 'the boosted run still gives scenes'
    passed = [c for c, p in (_through(rec, a, centre) for a in rec.turned) if p]
    assert len(passed) >= 2
    assert all(c > np.radians(45) for c in passed), passed      # every one that got through turned
    # the same vehicles, without the boost, went straight
    ids = set(base.agent_id)
    before = [c for c, p in (_through(base, a, centre) for a in rec.turned if a in ids) if p]
    assert before and max(before) < np.radians(30), before


def test_walk_on_never_takes_the_avoided_edge_nor_loops():
    class Lane:
        # a ring a -> b -> c -> a and a branch b -> x (length 100 m each)
        succ = {'a': ['b'], 'b': ['c', 'x'], 'c': ['a'], 'x': []}

        def getAllowed(self, lid):  # noqa: N802
            return []

        def getLinks(self, lid):  # noqa: N802
            e = lid.rsplit('_', 1)[0]
            return [(f'{n}_0', True, True, False, '', 'M', 's', 10.0) for n in self.succ[e]]

        def getEdgeID(self, lid):  # noqa: N802
            return lid.rsplit('_', 1)[0]

        def getLength(self, lid):  # noqa: N802
            return 100.0

    class Edge:
        def getLaneNumber(self, e):  # noqa: N802
            return 1

    class Ls:
        lane, edge = Lane(), Edge()

    rng = np.random.default_rng(0)
    for _ in range(20):
        path = simulate._walk_on(Ls(), 'a', 'passenger', rng, avoid='x')
        assert path == ['a', 'b', 'c']            # 300 m >= WALK_MIN_M, never x, never a again
    assert simulate._walk_on(Ls(), 'b', 'passenger', rng, avoid='c') == ['b', 'x']   # road ends
