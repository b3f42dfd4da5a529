"""truss_bringup.bag_recover on bags cut at every kind of place (no rclpy).

A bag is written with periodic flushes, the byte offset after every flush noted; a writer killed
at byte ``c`` leaves the first ``c`` bytes of that file. The recovered bag must hold exactly a
prefix of the written messages, at least every message flushed before ``c`` and none written after
the next flush, with their contents, readable by the indexed readers (``mcap``'s ``make_reader``
with its summary, and rosbags, which checks the recomputed type hashes).
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import yaml

from truss_bringup.bag import BagError, BagWriter, TypeRegistry, bag_topics, read_messages
from truss_bringup.bag_recover import (INCOMPLETE_SUFFIX, bag_is_complete, cut_short_info,
                                       recover_bag)

TIP = 'truss_msgs/msg/TipEvent'
POINT = 'geometry_msgs/msg/PointStamped'


@pytest.fixture(scope='module')
def written(tmp_path_factory):
    """A complete bag of 300 messages on two topics, flushed every 7 messages.

    Returns (bag dir, list of (topic, t_ns, value), list of (file offset, messages flushed))."""
    rng = np.random.default_rng(11)
    reg = TypeRegistry()
    header, stamp = reg.message_class('std_msgs/msg/Header'), reg.message_class(
        'builtin_interfaces/msg/Time')
    point = reg.message_class('geometry_msgs/msg/Point')
    bag = tmp_path_factory.mktemp('w') / 'bag'
    sent, flushed = [], []
    with BagWriter(bag, registry=reg, chunk_size=1 << 20) as w:
        w.add_topic('/truss/tip_events', TIP)
        w.add_topic('/planner/goal', POINT)
        for k in range(300):
            t = 1_000_000_000 + 10_000_000 * k
            h = header(stamp=stamp(sec=k, nanosec=0), frame_id='world')
            if rng.random() < 0.5:
                msg = reg.message_class(TIP)(
                    header=h, old_support=np.array([0, 1, 2], dtype=np.uint32),
                    new_support=np.array([1, 2, k % 6], dtype=np.uint32),
                    pivot=np.array([1, 2], dtype=np.uint32), angle=float(rng.normal()),
                    center_of_mass=point(x=0.0, y=0.0, z=0.0))
                w.write_msg('/truss/tip_events', t, msg)
                sent.append(('/truss/tip_events', t, msg.angle))
            else:
                msg = reg.message_class(POINT)(header=h, point=point(x=float(k), y=0.0, z=1.0))
                w.write_msg('/planner/goal', t, msg)
                sent.append(('/planner/goal', t, msg.point.x))
            if k % 7 == 6:
                w.flush()
                flushed.append((w.storage_file.stat().st_size, k + 1))
    return bag, sent, flushed


def _values(bag):
    out = []
    for m in read_messages(bag):
        v = m.msg.angle if m.topic == '/truss/tip_events' else m.msg.point.x
        out.append((m.topic, m.timestamp, v))
    return out


def _cut_copy(src_bag, dst_bag, n_bytes):
    dst_bag.mkdir()
    src = next(src_bag.glob('*.mcap'))
    (dst_bag / src.name).write_bytes(src.read_bytes()[:n_bytes])


def test_cut_anywhere_keeps_every_flushed_message(written, tmp_path):
    bag, sent, flushed = written
    size = next(bag.glob('*.mcap')).stat().st_size
    rng = np.random.default_rng(3)
    # a cut just before and just after every 5th flush point, and random places
    cuts = sorted({int(c) for c in rng.integers(64, size, 12)}
                  | {o + d for o, _n in flushed[::5] for d in (-1, 0, 1)})
    for i, cut in enumerate(cuts):
        cut_bag = tmp_path / f'cut{i}' / 'bag'
        cut_bag.parent.mkdir()
        _cut_copy(bag, cut_bag, cut)
        assert not bag_is_complete(cut_bag)
        if i == 0:
            with pytest.raises(BagError, match='the recording was not closed'):
                bag_topics(cut_bag)
        rep = recover_bag(cut_bag)
        assert rep.recovered and bag_is_complete(cut_bag)
        lower = max([n for off, n in flushed if off <= cut], default=0)
        upper = min([n for off, n in flushed if off > cut], default=len(sent))
        got = _values(cut_bag)
        assert lower <= len(got) <= upper, (cut, lower, len(got), upper)
        assert got == sent[:len(got)], cut   # a prefix, contents and log times intact
        assert rep.messages == len(got)
        assert sum(rep.counts.values()) == len(got)
        if got:
            assert rep.start_ns == sent[0][1] and rep.end_ns == sent[len(got) - 1][1]
        # the damaged original is kept byte for byte
        assert (cut_bag / ('bag.mcap' + INCOMPLETE_SUFFIX)).stat().st_size == cut


def test_recovered_bag_is_indexed_and_hashed(written, tmp_path):
    from mcap.reader import make_reader
    bag, sent, flushed = written
    cut_bag = tmp_path / 'bag'
    off, n = flushed[20]
    _cut_copy(bag, cut_bag, off + 3)
    rep = recover_bag(cut_bag)
    assert rep.messages == n and 'record' in rep.stop_reason
    with open(cut_bag / 'bag.mcap', 'rb') as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == n
        assert len(summary.chunk_indexes) >= 1
        assert sum(1 for _ in reader.iter_messages()) == n
    # rosbags reads metadata.yaml and checks nothing is missing; counts per topic agree
    expect = {}
    for topic, _t, _v in sent[:n]:
        expect[topic] = expect.get(topic, 0) + 1
    for engine in ('mcap', 'rosbags'):
        info = bag_topics(cut_bag, engine=engine)
        assert {t: i.count for t, i in info.items()} == expect
    meta = yaml.safe_load((cut_bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    reg = TypeRegistry()   # hashes from the .msg files, independent of the stored definitions
    for entry in meta['topics_with_message_count']:
        tm = entry['topic_metadata']
        assert tm['type_description_hash'] == reg.rihs01(tm['type'])
    assert meta['message_count'] == n
    assert cut_short_info(cut_bag)['recovered_messages'] == str(n)
    assert cut_short_info(bag) is None


def test_complete_bag_is_left_alone(written, tmp_path):
    bag, sent, _flushed = written
    copy = tmp_path / 'bag'
    shutil.copytree(bag, copy)
    before = {p.name: p.read_bytes() for p in copy.iterdir()}
    rep = recover_bag(copy)
    assert not rep.recovered and 'nothing to recover' in rep.describe()
    assert {p.name: p.read_bytes() for p in copy.iterdir()} == before
    # a run folder holding bag/ works too, and a recovered bag is not recovered twice
    run = tmp_path / 'run'
    (run / 'bag').mkdir(parents=True)
    src = next(bag.glob('*.mcap'))
    (run / 'bag' / src.name).write_bytes(src.read_bytes()[:src.stat().st_size // 2])
    assert recover_bag(run).recovered
    assert not recover_bag(run).recovered
    assert len(_values(run / 'bag')) > 0


def test_recover_rejects_what_is_no_bag(tmp_path):
    with pytest.raises(BagError, match='not a rosbag2 bag'):
        recover_bag(tmp_path)
    bad = tmp_path / 'bad'
    bad.mkdir()
    (bad / 'bad.mcap').write_bytes(b'this is not an mcap file at all')
    with pytest.raises(BagError, match='not an MCAP file'):
        recover_bag(bad)
    two = tmp_path / 'two'
    two.mkdir()
    (two / 'a.mcap').write_bytes(b'x')
    (two / 'b.mcap').write_bytes(b'y')
    with pytest.raises(BagError, match='expected one .mcap file to recover, found 2'):
        recover_bag(two)


def test_writer_rejects_bad_chunk_size(tmp_path):
    with pytest.raises(BagError, match='chunk_size must be at least 1 byte'):
        BagWriter(tmp_path / 'b', chunk_size=0)
