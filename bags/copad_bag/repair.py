"""``copad-bag repair BAG`` (alias ``reindex``): a complete bag from what is intact in a damaged one.

For a bag without its closing part (a recorder killed with SIGKILL, a power cut, a cut copy, a
corrupt tail or flipped bytes): the mcap storage file is read record by record
(:func:`copad_bag.mcapio.scan`); every chunk that parses (and decompresses to its claimed size)
is kept, a damaged stretch is skipped up to the next chunk that parses, and the messages are
written into a NEW bag (summary, chunk index, metadata.yaml) beside the input, which is only
read. What was dropped is listed with its byte offset, length and reason; messages of a channel
whose definition was lost with a dropped chunk are counted as dropped too.

sqlite3 bags (``.db3``): the committed transactions are the data; the database is copied
(with its journal / WAL, so a half-done commit is rolled back in the copy, not in the input) and
its messages are written into a new bag.

Where the repaired bag goes (``-o OUT`` otherwise): for a recorder's temporary folder
``<dir>/.<NAME>.partial-<pid>-<hex>/`` (or anything in it) ``<dir>/<NAME>`` (the name the recording
would have had), if that does not exist; for any other bag ``<bag>-repaired`` beside it.
"""
from __future__ import annotations

import re
import shutil
import sqlite3
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from . import mcapio
from .bagio import BagError, atomic_bag_writer, bag_folder, check_target

_PARTIAL = re.compile(r'^\.(?P<name>.+)\.partial-\d+-[0-9a-f]+$')


@dataclass
class RepairResult:
    source: Path
    out: Path
    storage_files: list = field(default_factory=list)
    recovered: int = 0
    per_topic: dict = field(default_factory=dict)
    chunks_kept: int = 0
    dropped: list = field(default_factory=list)      # (file, offset, length, reason)
    dropped_messages: int = 0                        # messages whose channel is unknown
    was_complete: bool = False

    def text(self, verbose: bool = False) -> str:
        lost = sum(n for _f, _o, n, _r in self.dropped)
        line = (f'repaired {self.source} -> {self.out}: recovered {self.recovered} messages '
                f'({self.chunks_kept} intact chunk(s)); dropped {len(self.dropped)} damaged '
                f'stretch(es), {lost} bytes')
        if self.dropped_messages:
            line += f', {self.dropped_messages} message(s) of channels whose definition was lost'
        if self.was_complete and not self.dropped:
            line += ' (the input was already complete)'
        lines = [line]
        shown = self.dropped if verbose else self.dropped[:3]
        lines += [f'  dropped {f} offset {o} ({n} bytes): {r}' for f, o, n, r in shown]
        if len(self.dropped) > len(shown):
            lines.append(f'  ... and {len(self.dropped) - len(shown)} more (--verbose)')
        if verbose:
            lines += [f'  {t}: {n}' for t, n in sorted(self.per_topic.items())]
        return '\n'.join(lines)


def find_storage(path: Path) -> list[Path]:
    """The storage files of BAG (a file, a bag folder or a recorder's temporary folder): for a
    folder with a readable metadata.yaml the files it lists (a stray .mcap beside them is not
    part of the bag), else every storage file in it (or in its ``<name>_0/`` folder)."""
    if path.is_file():
        if path.suffix not in ('.mcap', '.db3'):
            raise BagError(f'{path}: not a .mcap / .db3 storage file')
        return [path]
    if not path.is_dir():
        raise BagError(f'{path}: bag not found')
    files, _stray = mcapio.bag_storage_files(path)     # metadata.yaml's list where readable
    if not files:
        files = [f for d in sorted(path.iterdir()) if d.is_dir() for f in mcapio.storage_files(d)]
    if not files:
        raise BagError(f'{path}: no .mcap / .db3 storage file in it')
    kinds = {f.suffix for f in files}
    if len(kinds) > 1:
        raise BagError(f'{path}: holds both .mcap and .db3 files; repair one of them')
    return files


def default_out(path: Path) -> Path:
    for p in [path, *path.parents]:
        m = _PARTIAL.match(p.name)
        if m:
            target = p.parent / m['name']
            if not target.exists():
                return target
            return p.parent / f'{m["name"]}-repaired'
    folder = path.parent if path.is_file() else path
    if path.is_file() and not (folder / 'metadata.yaml').exists() and path.suffix:
        return path.parent / f'{path.stem}-repaired'
    return folder.parent / f'{bag_folder(folder).name}-repaired'


def _custom_data(files: list[Path], scans) -> dict:
    """custom_data of the original bag: its metadata.yaml if readable, else the copy rosbags
    embeds in the mcap's metadata record."""
    from ruamel.yaml import YAML
    texts = []
    meta = files[0].parent / 'metadata.yaml'
    if meta.is_file() and meta.stat().st_size <= (16 << 20):
        texts.append(meta.read_text(encoding='utf-8', errors='replace'))
    for s in scans:
        text = s.metadata.get('rosbag2', {}).get('serialized_metadata')
        if text:
            texts.append(text)
    for text in texts:
        try:
            dct = YAML(typ='safe').load(text)
            custom = dct['rosbag2_bagfile_information'].get('custom_data') or {}
            if isinstance(custom, dict):
                return {str(k): str(v) for k, v in custom.items()}
        except Exception:  # noqa: BLE001 - a damaged metadata copy is just not used
            continue
    return {}


def _connection(writer, store, topic, msgtype, schema, encoding, qos_text):
    from rosbags.rosbag2.metadata import parse_qos
    try:
        qos = parse_qos(qos_text) if qos_text else []
    except Exception:  # noqa: BLE001 - damaged QoS text: recorded without
        qos = []
    kw = dict(serialization_format=encoding or 'cdr', offered_qos_profiles=qos)
    if msgtype in store.types:
        return writer.add_connection(topic, msgtype, typestore=store, **kw)
    if schema is None:
        return None
    return writer.add_connection(topic, msgtype, msgdef=schema, rihs01='RIHS01_unknown', **kw)


def repair(path, out=None, *, force: bool = False) -> RepairResult:
    from copad_msgs_py.typestore import typestore
    path = Path(path)
    files = find_storage(path)
    out = bag_folder(Path(out)) if out is not None else default_out(path)
    out_abs = out.resolve()
    for f in files:
        if out_abs == f.resolve().parent or out_abs in f.resolve().parents:
            raise BagError(f'{out}: would hold the input {f}; give another -o OUT')
    check_target(out, force)
    res = RepairResult(path, out, files)
    store = typestore()
    if files[0].suffix == '.db3':
        return _repair_sqlite(files, res, store, force)
    scans = [mcapio.scan(f) for f in files]
    res.was_complete = all(s.complete for s in scans)
    custom = _custom_data(files, scans)
    with atomic_bag_writer(out, storage='mcap', force=force) as writer:
        for key, value in custom.items():
            writer.set_custom_data(key, value)
        conns = {}
        for s in scans:
            res.chunks_kept += s.chunks_kept
            res.dropped += [(s.path, o, n, r) for o, n, r in s.dropped]
            by_cid = {}
            for cid, ch in s.channels.items():
                schema = s.schemas.get(ch.schema_id)
                msgtype = schema.name if schema else None
                if msgtype is None:
                    continue
                key = (ch.topic, msgtype)
                if key not in conns:
                    conns[key] = _connection(
                        writer, store, ch.topic, msgtype,
                        schema.data.decode('utf-8', 'replace'), ch.message_encoding,
                        ch.metadata.get('offered_qos_profiles', ''))
                by_cid[cid] = conns[key]
            for t, cid, data in s.messages:
                conn = by_cid.get(cid)
                if conn is None:
                    res.dropped_messages += 1
                    continue
                writer.write(conn, t, data)
                res.recovered += 1
                res.per_topic[conn.topic] = res.per_topic.get(conn.topic, 0) + 1
            s.messages.clear()
    return res


def _repair_sqlite(files, res: RepairResult, store, force) -> RepairResult:
    res.was_complete = (files[0].parent / 'metadata.yaml').is_file()
    with tempfile.TemporaryDirectory(prefix='copad-repair-') as tmp, \
            atomic_bag_writer(res.out, storage='sqlite3', force=force) as writer:
        for f in files:
            copy = Path(tmp) / f.name
            shutil.copyfile(f, copy)
            for suffix in ('-journal', '-wal'):
                side = f.with_name(f.name + suffix)
                if side.is_file():
                    shutil.copyfile(side, copy.with_name(copy.name + suffix))
            try:
                db = sqlite3.connect(copy)
                topics = {row[0]: row[1:] for row in db.execute(
                    'SELECT id, name, type, serialization_format, offered_qos_profiles '
                    'FROM topics')}
                conns = {}
                for tid, (name, msgtype, fmt, qos) in topics.items():
                    conns[tid] = _connection(writer, store, name, msgtype, None, fmt, qos)
                for tid, ts, data in db.execute(
                        'SELECT topic_id, timestamp, data FROM messages ORDER BY id'):
                    conn = conns.get(tid)
                    if conn is None:
                        res.dropped_messages += 1
                        continue
                    writer.write(conn, int(ts), bytes(data))
                    res.recovered += 1
                    res.per_topic[conn.topic] = res.per_topic.get(conn.topic, 0) + 1
                db.close()
            except sqlite3.DatabaseError as e:
                raise BagError(f'{f}: cannot read as a rosbag2 sqlite3 database ({e})') from None
    return res
