"""copad_testing.load_module: a script imported by path, fresh each time, sys.path as before."""
import sys

import pytest

from copad_testing import load_module


def test_load_module_by_path(tmp_path):
    (tmp_path / 'helper_sib.py').write_text('VALUE = 41\n')
    script = tmp_path / 'my-script.py'
    script.write_text('import helper_sib\nCOUNT = helper_sib.VALUE + 1\n')
    before = list(sys.path)
    mod = load_module(script, 'my_script', sibling_imports=True)
    assert (mod.__name__, mod.COUNT) == ('my_script', 42) and sys.path == before
    assert 'my_script' not in sys.modules
    sys.modules.pop('helper_sib', None)
    assert load_module(tmp_path / 'helper_sib.py').__name__ == 'helper_sib'    # default: the stem
    with pytest.raises(ModuleNotFoundError):                  # no sibling imports unless asked
        load_module(script)
    assert sys.path == before
    other = load_module(script, 'my_script', sibling_imports=True)
    assert other is not mod                                    # a fresh module each call
    sys.modules.pop('helper_sib', None)
