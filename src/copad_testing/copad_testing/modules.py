"""Import a Python file that is no installed module (a script such as ``tools/demo.py``) by path.
ROS-free."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType


def load_module(path, name: str | None = None, *, sibling_imports: bool = False) -> ModuleType:
    """The file ``path`` run as a fresh module called ``name`` (default: the file's stem), not
    entered in ``sys.modules``. ``sibling_imports``: the file's folder is first on ``sys.path``
    while it runs (for a script that imports its neighbours) and taken off again after."""
    path = Path(path)
    spec = importlib.util.spec_from_file_location(name or path.stem, path)
    if spec is None or spec.loader is None:
        raise ImportError(f'{path}: cannot be loaded as a Python module')
    mod = importlib.util.module_from_spec(spec)
    folder = str(path.resolve().parent)
    if sibling_imports:
        sys.path.insert(0, folder)
    try:
        spec.loader.exec_module(mod)
    finally:
        if sibling_imports:
            sys.path.remove(folder)
    return mod
