"""Wire protocol: golden bytes, decoder resync, datagram checks. Runs under pytest and MicroPython."""

import binascii

from protocol import codec, datagram, framing, schema
from protocol.crc16 import crc16
from protocol.link import Link
from tests.portable.helpers import Lcg, load_json, raises


def _golden():
    return load_json("golden_frames.json")


def _close(a, b, tol):
    return abs(a - b) <= tol


def test_crc_check_value():
    # CRC-16/CCITT-FALSE catalogue check value.
    assert crc16(b"123456789") == 0x29B1


def test_hand_checked_chassis_cmd_layout():
    # sync a5 5a | len 6 | id 0x10 | seq 2 | vx 250 = fa 00 | vy -125 = 83 ff | wz 1.5 rad/s = 1500
    frame = framing.encode(schema.CHASSIS_CMD, 2, (250, -125, 1.5))
    assert frame[:11] == binascii.unhexlify("a55a061002fa0083ffdc05")
    crc = crc16(frame, 2, 11)
    assert frame[11] == crc & 0xFF and frame[12] == crc >> 8


def test_golden_vectors_encode_exactly():
    g = _golden()
    assert g["fingerprint"] == schema.FINGERPRINT, "schema changed: run python -m tools.golden"
    for v in g["vectors"]:
        got = framing.encode(v["id"], v["seq"], v["values"])
        assert binascii.hexlify(got).decode() == v["hex"], v["name"]


def test_golden_vectors_decode_exactly():
    for v in _golden()["vectors"]:
        dec = framing.FrameDecoder()
        msgs = dec.feed(binascii.unhexlify(v["hex"]))
        assert len(msgs) == 1, v["name"]
        mid, seq, values = msgs[0]
        assert mid == v["id"] and seq == v["seq"]
        for i in range(len(values)):
            assert _close(values[i], v["values"][i], 1e-9 * max(1, abs(v["values"][i]))), v["name"]


def test_every_single_byte_mutation_of_a_golden_frame_is_never_yielded():
    for v in _golden()["vectors"]:
        good = binascii.unhexlify(v["hex"])
        for pos in range(len(good)):
            for flip in (0x01, 0x80, 0xFF):
                bad = bytearray(good)
                bad[pos] ^= flip
                dec = framing.FrameDecoder()
                assert dec.feed(bad) == [], (v["name"], pos, flip)


def test_every_message_has_a_golden_vector():
    names = [v["name"] for v in _golden()["vectors"]]
    for _mid, name, _f, _d in schema.MESSAGES:
        assert name in names, name


def test_frame_recovered_after_garbage_truncation_and_bad_crc():
    good = framing.encode(schema.CHASSIS_CMD, 1, (100, 0, 0.0))
    bad_crc = bytearray(framing.encode(schema.CHASSIS_CMD, 2, (1, 2, 0.003)))
    bad_crc[6] ^= 0x10
    truncated = framing.encode(schema.IMU_SAMPLE, 3, (1, 0, 0, 9.75, 0, 0, 0, 1.0, 3, 0))[:9]
    stream = b"\x00\xa5\x13garbage\xa5" + truncated + bytes(bad_crc) + good
    dec = framing.FrameDecoder()
    out = []
    for i in range(len(stream)):
        out += dec.feed(stream[i : i + 1])
    assert out == [(schema.CHASSIS_CMD, 1, (100, 0, 0.0))]
    assert dec.errors["truncated"] >= 1
    assert dec.errors["bad_crc"] >= 1
    assert dec.errors["garbage_bytes"] > 0


def test_unknown_id_and_wrong_length_are_counted_not_yielded():
    def raw_frame(mid, payload):
        body = bytes([len(payload), mid, 0]) + payload
        crc = crc16(body)
        return b"\xa5\x5a" + body + bytes([crc & 0xFF, crc >> 8])

    dec = framing.FrameDecoder()
    assert dec.feed(raw_frame(0x7E, b"\x01\x02") + raw_frame(schema.ESTOP, b"\x01\x02")) == []
    assert dec.errors["unknown_id"] == 1 and dec.errors["bad_length"] == 1


def test_random_garbage_never_raises_and_memory_stays_bounded():
    rng = Lcg(1234)
    dec = framing.FrameDecoder()
    # Padding: a false frame start in the garbage holds a frame back by at most MAX_FRAME bytes.
    good = framing.encode(schema.ESTOP, 9, (1,)) + bytes(framing.MAX_FRAME)
    found = 0
    for _ in range(200):
        chunk = rng.bytes(rng.randint(0, 90))
        found += len([m for m in dec.feed(chunk) if m == (schema.ESTOP, 9, (1,))])
        assert dec._n <= framing.MAX_FRAME
        found += len([m for m in dec.feed(good) if m == (schema.ESTOP, 9, (1,))])
    assert found == 200


def test_round_trip_within_resolution_for_random_values():
    rng = Lcg(99)
    for _ in range(300):
        vx = rng.randint(-30000, 30000) + (rng.next() % 1000) / 1000.0
        wz = (rng.randint(-30000, 30000)) / 1000.0 + 0.0004
        dec = framing.FrameDecoder()
        ((mid, _seq, values),) = dec.feed(framing.encode(schema.CHASSIS_CMD, 0, (vx, 0, wz)))
        assert abs(values[0] - vx) <= 0.5 + 1e-9
        assert abs(values[2] - wz) <= codec.resolution(schema.CHASSIS_CMD, 2) / 2 + 1e-9


def test_encode_refuses_out_of_range_and_nan_naming_the_field():
    nan = float("nan")
    assert raises(codec.CodecError, framing.encode, schema.CHASSIS_CMD, 0, (40000, 0, 0.0))
    assert raises(codec.CodecError, framing.encode, schema.CHASSIS_CMD, 0, (0, nan, 0.0))
    assert raises(codec.CodecError, framing.encode, schema.CHASSIS_CMD, 0, (0, 0))
    try:
        framing.encode(schema.CHASSIS_CMD, 0, (0, 0, 99.0))
    except codec.CodecError as e:
        assert "chassis_cmd.wz" in str(e)
    else:
        raise AssertionError("no error")


def test_sequence_gaps_counted():
    dec = framing.FrameDecoder()
    for seq in (250, 251, 254, 255, 0, 3):
        dec.feed(framing.encode(schema.ESTOP, seq, (0,)))
    assert dec.frames == 6 and dec.lost == 2 + 2


def test_link_refuses_peer_with_other_fingerprint():
    wire = []
    pi = Link(wire.append, schema.NODE_PI, fingerprint=schema.FINGERPRINT ^ 1)
    board = Link(lambda b: None, schema.NODE_CHASSIS)
    pi.heartbeat(10, 0)
    board.receive(b"".join(wire))
    assert not board.peer_ok and board.mismatches == 1
    assert "%08x" % (schema.FINGERPRINT ^ 1) in board.mismatch_text()
    good = Link(wire.append, schema.NODE_PI)
    del wire[:]
    good.heartbeat(20, 0)
    board.receive(b"".join(wire))
    assert board.peer_ok and board.peer_node == schema.NODE_PI


def _pose(seq, x=600.0, age=120.0):
    return (7, x, 1400.0, 0.5, age, 2.0, 0.02, seq)


def test_datagram_accepts_good_and_rejects_each_bad_kind_with_its_reason():
    key = b"team-secret"
    v = datagram.PoseValidator(key=key, max_age_ms=300.0)
    values, why = v.check(datagram.encode_pose(_pose(10), key))
    assert why is None and values[0] == 7 and values[7] == 10
    cases = (
        (datagram.encode_pose(_pose(11), b"other-key"), "bad_mac"),
        (datagram.encode_pose(_pose(12)), "unauthenticated"),
        (datagram.encode_pose(_pose(10), key), "replayed"),
        (datagram.encode_pose(_pose(13), key)[:-1], "bad_length"),
        (b"XX" + datagram.encode_pose(_pose(14), key)[2:], "bad_magic"),
        (datagram.encode_pose(_pose(15), key, fingerprint=1), "fingerprint"),
        (datagram.encode_pose(_pose(16, age=900.0), key), "stale"),
        (datagram.encode_pose(_pose(17, x=9000.0), key), "out_of_range"),
        (b"", "bad_length"),
    )
    for data, reason in cases:
        got, why = v.check(data)
        assert got is None and why == reason, (reason, why)
    assert v.accepted == 1


def test_datagram_with_nan_field_rejected():
    import struct

    v = datagram.PoseValidator()
    good = bytearray(datagram.encode_pose(_pose(5)))
    struct.pack_into("<f", good, 6 + 2, float("nan"))  # x
    assert v.check(bytes(good)) == (None, "bad_value")
    assert v.check(datagram.encode_pose(_pose(6)))[1] is None


def test_datagram_mac_but_no_key_is_a_config_error():
    v = datagram.PoseValidator()
    assert v.check(datagram.encode_pose(_pose(5), b"k"))[1] == "unexpected_mac"


def test_hmac_matches_rfc4231_case_2():
    mac = datagram.hmac_sha256(b"Jefe", b"what do ya want for nothing?")
    assert binascii.hexlify(mac) == (
        b"5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
    )


def test_replay_windows_are_per_marker_and_epoch_and_tolerate_reordering():
    key = b"0123456789abcdef"
    v = datagram.PoseValidator(key=key, max_age_ms=300.0)
    ep = 0x1234

    def send(seq, marker=7, now=0.0):
        data = datagram.encode_pose((marker, 600.0, 1400.0, 0.5, 10.0, 2.0, 0.02, seq), key)
        return v.check(data, now)[1]

    assert send(datagram.make_seq(ep, 5)) is None
    assert send(datagram.make_seq(ep, 7)) is None
    assert send(datagram.make_seq(ep, 6)) is None  # one step late: accepted once
    assert send(datagram.make_seq(ep, 6)) == "replayed"
    assert send(datagram.make_seq(ep, 7 + datagram.WINDOW)) is None
    assert send(datagram.make_seq(ep, 7)) == "replayed"  # now beyond the window
    # Another marker's or another epoch's seq of 2^64-1 blocks nobody.
    assert send((1 << 64) - 1, marker=9) is None
    assert send((1 << 64) - 1) is None
    assert send(datagram.make_seq(ep, 8 + datagram.WINDOW)) is None
    # A new epoch (the sender restarted) opens its own stream; when the marker's streams are full,
    # it replaces only one that has been silent, and that epoch is never accepted again.
    for e in (0x2000, 0x2001):
        assert send(datagram.make_seq(e, 1), now=0.5) is None
    assert send(datagram.make_seq(ep, 9 + datagram.WINDOW), now=0.55) is None
    assert send(datagram.make_seq(0x3000, 1), now=0.6) == "replayed"  # all 4 busy
    assert send(datagram.make_seq(0x3000, 1), now=5.0) is None  # the oldest silent: replaced
    assert send(datagram.make_seq(ep, 10 + datagram.WINDOW), now=5.1) is None  # ep was in use
    stale = [k for k in v.guard.retired]
    assert stale == [(7, 0xFFFFFFFF)]
    assert send(datagram.make_seq(stale[0][1], 1000), marker=stale[0][0], now=9.0) == "replayed"


def test_datagram_fields_out_of_bounds_are_refused():
    v = datagram.PoseValidator()
    assert (
        v.check(datagram.encode_pose((7, 600.0, 1400.0, 7.0, 10.0, 2.0, 0.02, 1)))[1]
        == "out_of_range"
    )
    assert (
        v.check(datagram.encode_pose((7, 600.0, 1400.0, 0.5, 10.0, 2e4, 0.02, 2)))[1]
        == "out_of_range"
    )
    assert (
        v.check(datagram.encode_pose((7, 600.0, 1400.0, 0.5, 10.0, 2.0, 4.0, 3)))[1]
        == "out_of_range"
    )
    assert v.check(datagram.encode_pose((7, 600.0, 1400.0, 0.5, 10.0, 2.0, 0.02, 4)))[1] is None
