"""Round trip of one message of every truss_msgs type (and the standard types the stack records)
through a rosbag2 MCAP bag written by truss_bringup.bag.

Written: rclpy messages serialised by rclpy (the middleware's own CDR). Read back twice,
independently: with the rosbags reader (types rebuilt only from the definitions stored in the bag)
and with the ``mcap`` library + rclpy deserialisation. Also checks the stored type hashes against
the ones rosidl generated at build time (``share/<pkg>/msg/<Type>.json``).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import REPO_ROOT

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip('rclpy')
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

TRUSS_TYPES = sorted(p.stem for p in (REPO_ROOT / 'src' / 'truss_msgs' / 'msg').glob('*.msg'))
STANDARD = ['sensor_msgs/msg/JointState', 'visualization_msgs/msg/MarkerArray',
            'rosgraph_msgs/msg/Clock', 'geometry_msgs/msg/Twist', 'geometry_msgs/msg/PointStamped']


def _msg_class(msgtype: str):
    import importlib
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def _fill(msg, rng: np.random.Generator, depth: int = 0):
    """Fill every field of an rclpy message with seeded non-default values."""
    for field, ftype in msg.get_fields_and_field_types().items():
        setattr(msg, field, _value(getattr(msg, field), ftype, rng, depth))
    return msg


def _scalar(ftype: str, rng):
    if ftype == 'double':
        return float(rng.normal() * 3.0)
    if ftype == 'float':   # exactly representable, so the float32 round trip is exact
        return float(np.float32(rng.normal() * 3.0))
    if ftype == 'boolean':
        return bool(rng.integers(0, 2))
    if ftype in ('uint8', 'octet', 'byte', 'char'):
        return int(rng.integers(1, 200))
    if ftype.startswith('uint'):
        return int(rng.integers(1, 10_000))
    if ftype.startswith('int'):
        return int(rng.integers(-5000, 5000))
    if ftype.startswith('string') or ftype.startswith('wstring'):
        return f'txt{int(rng.integers(0, 1000))}'
    return None


def _value(current, ftype: str, rng, depth: int):
    if ftype.startswith('sequence<') or ftype.endswith(']'):
        if ftype.startswith('sequence<'):
            inner = ftype[len('sequence<'):-1].split(',')[0]
            count = int(rng.integers(1, 4)) if depth < 2 else 0
        else:
            inner, n = ftype[:-1].split('[')
            count = int(n)
        items = []
        for _ in range(count):
            s = _scalar(inner, rng)
            items.append(s if s is not None else _fill(_msg_class(_norm(inner))(), rng, depth + 1))
        if ftype.endswith(']') and _scalar(inner, rng) is not None and inner not in (
                'string', 'boolean'):
            return np.array(items, dtype=current.dtype)
        return items
    s = _scalar(ftype, rng)
    if s is not None:
        return s
    return _fill(type(current)(), rng, depth + 1)


def _norm(t: str) -> str:
    p = t.split('/')
    return f'{p[0]}/msg/{p[1]}' if len(p) == 2 else t


def _as_plain(obj):
    """Nested plain-python view of an rclpy or rosbags message (for comparing the two)."""
    if hasattr(obj, 'get_fields_and_field_types'):
        return {f: _as_plain(getattr(obj, f)) for f in obj.get_fields_and_field_types()}
    if hasattr(obj, '__dataclass_fields__'):
        # rosbags dataclasses also carry the constants (upper case) and __msgtype__
        return {f: _as_plain(getattr(obj, f)) for f in obj.__dataclass_fields__
                if f != '__msgtype__' and not f.isupper()}
    if isinstance(obj, np.ndarray):
        return [_as_plain(v) for v in obj.tolist()]
    if isinstance(obj, (list, tuple)) or type(obj).__name__ == 'array':
        return [_as_plain(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    return obj


def _json_hash(msgtype: str) -> str | None:
    pkg, _, name = msgtype.split('/')
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        f = Path(prefix) / 'share' / pkg / 'msg' / f'{name}.json'
        if f.is_file():
            data = json.loads(f.read_text())
            for h in data['type_hashes']:
                if h['type_name'] == msgtype:
                    return h['hash_string']
    return None


@pytest.fixture(scope='module')
def written_bag(tmp_path_factory):
    from truss_bringup.bag import BagWriter, qos_from_fields
    rng = np.random.default_rng(7)
    bag = tmp_path_factory.mktemp('rt') / 'bag'
    sent = {}
    msgtypes = [f'truss_msgs/msg/{t}' for t in TRUSS_TYPES] + STANDARD
    with BagWriter(bag) as writer:
        for k, msgtype in enumerate(msgtypes):
            msg = _fill(_msg_class(msgtype)(), rng)
            topic = '/rt/' + msgtype.split('/')[-1].lower()
            writer.add_topic(topic, msgtype, [qos_from_fields('reliable', 'volatile', depth=10)])
            writer.write(topic, 1_000_000_000 + k * 1000, serialize_message(msg))
            sent[topic] = (msgtype, msg)
    return bag, sent


def test_every_truss_msgs_type_is_covered():
    assert len(TRUSS_TYPES) >= 9
    assert 'TrussState' in TRUSS_TYPES and 'AdmmExchange' in TRUSS_TYPES


def test_metadata_is_rosbag2_mcap(written_bag):
    bag, sent = written_bag
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap'
    assert meta['version'] >= 8
    files = meta['relative_file_paths']
    assert len(files) == 1 and files[0].endswith('.mcap') and (bag / files[0]).is_file()
    assert meta['message_count'] == len(sent)
    listed = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert set(listed) == set(sent)
    for topic, (msgtype, _msg) in sent.items():
        entry = listed[topic]
        assert entry['message_count'] == 1
        assert entry['topic_metadata']['type'] == msgtype
        assert entry['topic_metadata']['serialization_format'] == 'cdr'
        # the hash the bag stores is the one rosidl generated when the package was built
        expected = _json_hash(msgtype)
        assert expected is not None, f'no rosidl type hash json for {msgtype}'
        assert entry['topic_metadata']['type_description_hash'] == expected


@pytest.mark.parametrize('engine', ['rosbags', 'mcap'])
def test_reader_roundtrip(written_bag, engine):
    """rosbags engine: AnyReader (metadata.yaml, stored hashes checked against the stored
    definitions); mcap engine: the mcap library with types built from the MCAP schemas."""
    from truss_bringup.bag import bag_topics, read_messages
    bag, sent = written_bag
    info = bag_topics(bag, engine=engine)
    assert {t: (i.msgtype, i.count) for t, i in info.items()} == {
        t: (mt, 1) for t, (mt, _m) in sent.items()}
    got = {m.topic: m for m in read_messages(bag, engine=engine)}
    assert set(got) == set(sent)
    for topic, (msgtype, msg) in sent.items():
        assert got[topic].msgtype == msgtype
        assert _as_plain(got[topic].msg) == _as_plain(msg), topic
        # constants survive too (they are part of the stored definition)
        for name in got[topic].msg.__dataclass_fields__:
            if name.isupper():
                assert getattr(got[topic].msg, name) == getattr(type(msg), name), (topic, name)


def test_mcap_library_roundtrip(written_bag):
    from mcap.reader import make_reader
    bag, sent = written_bag
    mcap_file = next(bag.glob('*.mcap'))
    seen = {}
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == len(sent)
        for schema, channel, message in reader.iter_messages():
            msgtype, original = sent[channel.topic]
            assert channel.message_encoding == 'cdr'
            assert schema.encoding == 'ros2msg'
            assert schema.name == msgtype
            text = schema.data.decode()
            # full definition: every nested type is included after a separator line
            for field_type in original.get_fields_and_field_types().values():
                inner = field_type.replace('sequence<', '').rstrip('>').split('[')[0]
                if '/' in inner:
                    assert f'MSG: {inner}' in text, (msgtype, inner)
            back = deserialize_message(message.data, type(original))
            assert back == original, channel.topic
            seen[channel.topic] = True
    assert set(seen) == set(sent)


def test_writer_rejects_bad_input(tmp_path):
    from truss_bringup.bag import BagError, BagWriter, TypeRegistry, bag_topics
    with BagWriter(tmp_path / 'b') as writer:
        writer.add_topic('/a', 'truss_msgs/msg/TipEvent')
        with pytest.raises(BagError, match="topic '/a' already recorded as"):
            writer.add_topic('/a', 'truss_msgs/msg/TrussState')
        with pytest.raises(BagError, match="topic '/b' was not added"):
            writer.write('/b', 0, b'')
        with pytest.raises(BagError, match="no .msg definition found"):
            writer.add_topic('/c', 'truss_msgs/msg/NoSuchType')
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'b')
    with pytest.raises(BagError, match='not a rosbag2 bag'):
        bag_topics(tmp_path)
    with pytest.raises(BagError, match='expected "pkg/msg/Name"'):
        TypeRegistry().ensure('nonsense')


def test_default_messages_roundtrip(tmp_path):
    """Default messages (empty sequences): rclpy's serialize_message pads them past their
    content; the reader must still return every field."""
    from truss_bringup.bag import BagWriter, read_messages
    sent = {}
    with BagWriter(tmp_path / 'bag') as writer:
        for t in TRUSS_TYPES:
            msg = _msg_class(f'truss_msgs/msg/{t}')()
            writer.add_topic(f'/d/{t}', f'truss_msgs/msg/{t}')
            writer.write(f'/d/{t}', 5, serialize_message(msg))
            sent[f'/d/{t}'] = msg
    got = {m.topic: m.msg for m in read_messages(tmp_path / 'bag')}
    assert set(got) == set(sent)
    for topic, msg in sent.items():
        assert _as_plain(got[topic]) == _as_plain(msg), topic
