import logging
import pickle

from copad_dataset.errors import DatasetError, RepairReport


def test_error_message_format():
    assert str(DatasetError('a.csv', 3, 'x', 'not a number')) == "a.csv:3: column 'x': not a number"
    assert str(DatasetError('a.csv', 1, reason='empty')) == 'a.csv:1: empty'
    assert str(DatasetError('m.json', column='LANE', reason='missing')) == \
        "m.json: column 'LANE': missing"
    e = pickle.loads(pickle.dumps(DatasetError('a.csv', 3, 'x', 'bad')))
    assert (e.path, e.line, e.column, e.reason) == ('a.csv', 3, 'x', 'bad')


def test_report_counts_merges_and_logs(caplog):
    rep = RepairReport()
    assert rep.summary() == 'no repairs' and not rep
    with caplog.at_level(logging.WARNING, logger='copad_dataset'):
        rep.add('unsorted', path='a.csv')
        rep.add('duplicate_row', 2, path='a.csv')
        rep.add('heading_flip', 0, path='a.csv')  # nothing repaired: not recorded
    assert len(caplog.records) == 2 and 'a.csv' in caplog.records[1].getMessage()
    other = RepairReport()
    other.add('unsorted', path='b.csv')
    rep.merge(other)
    assert rep['unsorted'] == 2 and rep['duplicate_row'] == 2 and rep['heading_flip'] == 0
    assert rep.total == 4
    assert rep.summary() == '4 repairs: duplicate_row=2, unsorted=2'
