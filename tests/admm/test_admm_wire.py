"""The hand-written CDR codec of AdmmExchange agrees with rclpy's serializer both ways."""
import numpy as np
import pytest

pytestmark = pytest.mark.ros


@pytest.mark.parametrize('sender,n', [('vertex_2', 18), ('module_11', 0), ('m', 5), ('abc', 1),
                                      ('module_1', 12)])
def test_codec_round_trips_with_rclpy(sender, n):
    from rclpy.serialization import deserialize_message, serialize_message
    from truss_msgs.msg import AdmmExchange

    from admm_node.wire import decode, encode
    x = np.random.default_rng(n).standard_normal(n)
    m = AdmmExchange()
    m.stamp.sec, m.stamp.nanosec = 12, 345
    m.sender, m.sender_id, m.cycle, m.phase, m.iteration = sender, 7, 2 ** 40 + 3, 1, 99
    m.x = x.tolist()
    m.primal_residual, m.dual_residual, m.converged = 0.5, 1.5, True
    d = decode(serialize_message(m))
    assert (d.sender, d.sender_id, d.cycle, d.phase, d.iteration) == (sender, 7, 2 ** 40 + 3, 1, 99)
    np.testing.assert_array_equal(d.x, x)
    assert (d.primal, d.dual, d.converged) == (0.5, 1.5, True)
    back = deserialize_message(encode(sender, 7, 2 ** 40 + 3, 1, 99, x, 0.5, 1.5, True, 12, 345),
                               AdmmExchange)
    assert back.sender == sender and back.cycle == 2 ** 40 + 3 and back.iteration == 99
    assert back.stamp.sec == 12 and back.stamp.nanosec == 345 and back.converged
    np.testing.assert_array_equal(np.array(back.x), x)
    assert len(encode(sender, 7, 2 ** 40 + 3, 1, 99, x)) == len(serialize_message(m))


def test_malformed_bytes_rejected():
    from admm_node.wire import WireError, decode, encode
    good = encode('vertex_1', 1, 0, 0, 0, np.ones(6))
    with pytest.raises(WireError, match='malformed AdmmExchange|past the end'):
        decode(good[:40])
    with pytest.raises(WireError, match='not little-endian CDR'):
        decode(b'\x00\x00' + good[2:])


@pytest.mark.parametrize('sender,n', [('vertex_2', 18), ('module_11', 0), ('m', 5), ('abc', 1),
                                      ('module_1', 12), ('abcdefghijklm', 3)])
def test_fast_encoder_decoder_match_the_reference_codec_and_rclpy(sender, n):
    from rclpy.serialization import deserialize_message, serialize_message
    from truss_msgs.msg import AdmmExchange

    from admm_node.wire import Decoder, Encoder, encode
    x = np.random.default_rng(n + 1).standard_normal(n)
    for cycle, phase, it in ((0, 0, 0), (2 ** 40 + 3, 2, 2 ** 32 - 1)):
        fast = Encoder(sender, 7).encode(cycle, phase, it, x, 0.5, 1.5, True, 12, 345)
        assert fast == encode(sender, 7, cycle, phase, it, x, 0.5, 1.5, True, 12, 345)
        back = deserialize_message(fast, AdmmExchange)
        assert (back.sender, back.sender_id, back.cycle, back.phase, back.iteration) == \
            (sender, 7, cycle, phase, it)
        np.testing.assert_array_equal(np.array(back.x), x)
        m = AdmmExchange()
        m.sender, m.sender_id, m.cycle, m.phase, m.iteration = sender, 7, cycle, phase, it
        m.x = x.tolist()
        m.primal_residual, m.dual_residual, m.converged = 0.5, 1.5, True
        sid, c, p, i, xd, pr, du, conv = Decoder(sender).decode(serialize_message(m))
        assert (sid, c, p, i, pr, du, conv) == (7, cycle, phase, it, 0.5, 1.5, True)
        np.testing.assert_array_equal(xd, x)


def test_fast_decoder_rejects_other_senders_and_truncated_bytes():
    from admm_node.wire import Decoder, Encoder, WireError
    good = Encoder('vertex_1', 1).encode(0, 0, 0, np.ones(6))
    with pytest.raises(WireError, match='not an AdmmExchange of vertex_2'):
        Decoder('vertex_2').decode(good)
    with pytest.raises(WireError, match='malformed AdmmExchange from vertex_1'):
        Decoder('vertex_1').decode(good[:60])


@pytest.mark.parametrize('sender,n', [('vertex_2', 18), ('module_11', 0), ('m', 5),
                                      ('abcdefghijklm', 3)])
def test_decode_round_equals_decode_and_rejects_every_truncation(sender, n):
    """The round fast path returns decode's first five fields for rclpy-serialized messages and
    rejects every truncated prefix, as decode does."""
    from rclpy.serialization import serialize_message
    from truss_msgs.msg import AdmmExchange

    from admm_node.wire import Decoder, WireError
    m = AdmmExchange()
    m.sender, m.sender_id, m.cycle, m.phase, m.iteration = sender, 4, 2 ** 33 + 1, 1, 77
    m.x = np.random.default_rng(n).standard_normal(n).tolist()
    m.primal_residual, m.dual_residual, m.converged = 0.25, 2.0, False
    raw = serialize_message(m)
    dec = Decoder(sender)
    sid, c, p, i, x = dec.decode_round(raw)
    full = dec.decode(raw)
    assert (sid, c, p, i) == full[:4] == (4, 2 ** 33 + 1, 1, 77)
    np.testing.assert_array_equal(x, full[4])
    for k in range(len(raw)):
        with pytest.raises(WireError, match=f'AdmmExchange (of|from) {sender}'):
            dec.decode_round(raw[:k])
        with pytest.raises(WireError):
            dec.decode(raw[:k])
