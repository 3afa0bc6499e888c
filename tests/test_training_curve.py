"""tools/plot_training_curve.py: a curve over two validation sets and a reference row."""
import sys
from pathlib import Path

from copad_testing import load_module

ROOT = Path(__file__).resolve().parents[1]
FIELDS = 'epoch,train_loss,train_reg,train_cls,train_anchor,lr,val_minFDE,val_all_minFDE,val_MR,complete,val_set'


def _tool():
    return load_module(ROOT / 'tools' / 'plot_training_curve.py')


def test_two_val_sets_are_two_lines_and_a_reference_row_has_no_train_point(tmp_path, monkeypatch):
    rows = ['1,5.0,1.5,1.7,2.0,3e-4,4.0,3.0,0.6,True,seed 21',
            '2,4.8,1.4,1.7,1.8,2e-4,,,,False,',                    # stopped by the budget
            '2,4.5,1.3,1.6,1.6,2e-4,3.5,2.6,0.5,True,seed 21',
            '2,,,,,,2.6,2.1,0.35,True,seed 24',                    # the start, on the new set
            '3,4.1,1.1,1.7,1.3,2e-4,2.3,1.9,0.37,True,seed 24']
    csv_path = tmp_path / 'metrics.csv'
    csv_path.write_text('\n'.join([FIELDS, *rows]) + '\n')
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    captured = {}
    monkeypatch.setattr(plt.Figure, 'savefig',
                        lambda self, path, **kw: captured.update(fig=self, path=path))
    tool = _tool()
    assert tool.main([str(csv_path), str(tmp_path / 'curve.png')]) == 0
    train_ax, val_ax, mr_ax = captured['fig'].axes
    total = train_ax.lines[0]
    assert list(total.get_xdata()) == [1, 2, 3] and list(total.get_ydata()) == [5.0, 4.5, 4.1]
    fde = [ln for ln in val_ax.lines if ln.get_label().startswith('TARGET_AGENT minFDE')]
    assert [ln.get_label() for ln in fde] == ['TARGET_AGENT minFDE [m] (seed 21)',
                                              'TARGET_AGENT minFDE [m] (seed 24)']
    assert list(fde[0].get_ydata()) == [4.0, 3.5] and list(fde[1].get_xdata()) == [2, 3]
    assert [list(ln.get_ydata()) for ln in mr_ax.lines] == [[0.6, 0.5], [0.35, 0.37]]


def test_missing_file_is_one_line_and_exit_2(tmp_path, capsys):
    assert _tool().main([str(tmp_path / 'nope.csv'), str(tmp_path / 'x.png')]) == 2
    assert capsys.readouterr().err.strip() == f'{tmp_path / "nope.csv"}: no such file'
