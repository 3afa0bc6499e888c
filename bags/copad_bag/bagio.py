"""Writing a bag under a temporary name and renaming it into place when complete.

Names follow rosbag2: the bag is the folder OUT (:func:`bag_folder`: without a ``.mcap`` / ``.db3``
extension) holding ``<name>_0.mcap`` (``_0.db3``) and ``metadata.yaml``. rosbags names the storage
file after the folder it writes, so a bag being written lives in
``<OUT parent>/.<OUT name>.partial-<pid>-<random>/<OUT name>_0/``; only after the writer closed
cleanly (index and metadata.yaml written) is that folder renamed to OUT (one ``rename`` on the same
file system). Bags written before (``x.mcap/x.mcap.mcap``) still read: readers follow
``metadata.yaml``. On any error or interruption the temporary folder is removed, so there is never
a half bag under the final name. With ``force`` an existing OUT is replaced only at that last
moment (the old bag survives a failed run), and only if it is a rosbag2 folder (has metadata.yaml)
or an empty folder: ``--force`` never deletes anything else.
"""
from __future__ import annotations

import os
import secrets
import shutil
from contextlib import contextmanager
from pathlib import Path

from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}


class BagError(Exception):
    """A bag cannot be written / read / played as asked; the message says which file and why."""


def _replaceable(path: Path) -> bool:
    return path.is_dir() and not path.is_symlink() and (
        (path / 'metadata.yaml').is_file() or not any(path.iterdir()))


def check_target(out: str | os.PathLike, force: bool) -> Path:
    """Raise BagError unless OUT may be written (absent, or replaceable with ``force``)."""
    out = Path(out)
    if out.exists() or out.is_symlink():
        if not force:
            raise BagError(f'{out}: exists already (use --force to replace it)')
        if not _replaceable(out):
            raise BagError(f'{out}: exists and is not a rosbag2 folder (no metadata.yaml); '
                           'refusing to replace it even with --force')
    if out.parent != Path('') and out.parent.exists() and not out.parent.is_dir():
        raise BagError(f'{out.parent}: not a folder')
    return out


#: Extensions of a bag's storage file; rosbag2 names the bag folder without them.
BAG_EXTENSIONS = ('.mcap', '.db3')


def bag_folder(out: str | os.PathLike) -> Path:
    """The bag folder for ``-o OUT``: OUT without a ``.mcap`` / ``.db3`` extension."""
    out = Path(out)
    if out.suffix in BAG_EXTENSIONS and out.stem:
        return out.with_suffix('')
    return out


def storage_file_name(folder: str | os.PathLike, storage: str) -> str:
    """rosbag2's name of the (first) storage file in ``folder``: ``<name>_0.mcap`` / ``.db3``."""
    return f'{Path(folder).name}_0.{"mcap" if storage == "mcap" else "db3"}'


@contextmanager
def atomic_bag_writer(out: str | os.PathLike, *, storage: str = 'mcap', force: bool = False,
                      compress: bool = False):
    """Context manager yielding an open rosbags :class:`Writer` whose bag appears at ``out`` only
    when the block finished without an exception, holding :func:`storage_file_name` (``out`` is
    the folder as given; callers taking ``-o OUT`` pass :func:`bag_folder` of it). ``compress``:
    zstd-compressed mcap chunks (readable by every mcap reader, rosbag2's included); mcap only."""
    if storage not in STORAGES:
        raise BagError(f'unknown storage {storage!r}; known: {", ".join(STORAGES)}')
    if compress and storage != 'mcap':
        raise BagError('compression is supported for mcap storage only')
    out = check_target(out, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_root = out.parent / f'.{out.name}.partial-{os.getpid()}-{secrets.token_hex(3)}'
    tmp_root.mkdir()
    done = tmp_root / Path(storage_file_name(out, storage)).stem
    writer = Writer(done, version=9, storage_plugin=STORAGES[storage])
    if compress:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    try:
        writer.open()
        yield writer
        writer.close()
        _commit(done, out, force)
    except BaseException:
        try:
            writer.abort()
        finally:
            shutil.rmtree(tmp_root, ignore_errors=True)
        raise
    shutil.rmtree(tmp_root, ignore_errors=True)


def _commit(done: Path, out: Path, force: bool) -> None:
    old = None
    if out.exists() or out.is_symlink():
        check_target(out, force)   # re-checked: something may have appeared meanwhile
        old = out.parent / f'.{out.name}.old-{os.getpid()}-{secrets.token_hex(3)}'
        os.rename(out, old)
    try:
        os.rename(done, out)
    except BaseException:
        if old is not None:
            os.rename(old, out)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
