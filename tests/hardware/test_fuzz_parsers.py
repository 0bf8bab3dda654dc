"""Property-based fuzzing (hypothesis, derandomized) of the two parsers that face the outside world:
the serial frame parser (:mod:`softkoop.hardware.wire`) and the NatNet packet handler.

Properties: no exception escapes; no false frame (every frame the serial parser returns was really
in the stream, every valid frame embedded in garbage is found, a truncated NatNet packet is never
accepted, an accepted pose is finite and inside the workspace); and the time per packet is measured
and kept far below a generous bound (the per-packet budget is 20 ms; the bound asserted is 0.25 s so
that a loaded machine's scheduling cannot fail it).
"""
from __future__ import annotations

import struct
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from natnet import Version

from softkoop.hardware import NatNetSource
from softkoop.hardware.fake_natnet import encode_frame
from softkoop.hardware.wire import ACK, CMD_SET, CMD_ZERO, MAX_CHANNELS, FrameParser, encode_ack, \
    encode_command, encode_zero

FUZZ = settings(max_examples=300, derandomize=True, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
BOUND = 0.25      # s per packet: generous; the measured maximum is printed with -s

counts = st.lists(st.integers(0, 65535), min_size=0, max_size=MAX_CHANNELS)
frames = st.one_of(
    st.builds(lambda s, c: encode_command(s, np.array(c, np.uint16)), st.integers(0, 0xFFFF), counts),
    st.builds(encode_zero, st.integers(0, 0xFFFF)),
    st.builds(lambda s, t, c: encode_ack(s, t, np.array(c, np.uint16)), st.integers(0, 0xFFFF),
              st.integers(0, 255), counts))
garbage = st.binary(max_size=80).map(lambda b: b.replace(b"\xA5\x5A", b"\xA5\x00"))   # no sync inside


def _encode(f) -> bytes:
    if f.kind == CMD_SET:
        return encode_command(f.seq, f.counts)
    if f.kind == CMD_ZERO:
        return encode_zero(f.seq)
    return encode_ack(f.seq, f.status, f.counts)


@FUZZ
@given(st.binary(max_size=600), st.integers(1, 64))
def test_serial_parser_survives_any_bytes_and_invents_no_frame(data, chunk):
    p = FrameParser()
    out = []
    for i in range(0, len(data), chunk):
        out += p.feed(data[i:i + chunk])
    for f in out:                                   # whatever it returns was really sent, CRC and all
        assert f.kind in (CMD_SET, CMD_ZERO, ACK) and f.counts.size <= MAX_CHANNELS
        assert _encode(f) in data


@FUZZ
@given(st.lists(st.tuples(garbage, frames), min_size=1, max_size=8), st.integers(1, 64))
def test_serial_parser_finds_every_frame_between_garbage(parts, chunk):
    stream = b"".join(g + f for g, f in parts)
    p = FrameParser()
    out = []
    for i in range(0, len(stream), chunk):
        out += p.feed(stream[i:i + chunk])
    sent = [f for _, f in parts]
    got = [_encode(f) for f in out]
    assert got[-len(sent):] == sent                # in order; garbage may add only real-looking prefixes
    for g in got[:-len(sent)]:
        assert g in stream


def _source(version=(3, 0)) -> NatNetSource:
    src = NatNetSource(rigid_body_id=1)             # never opened: packets go straight to handle()
    src.protocol = Version(*version)
    return src


def _timed(src, pkt):
    t = time.perf_counter()
    m = src.handle(pkt, 0.0)
    return m, time.perf_counter() - t


def _check_accepted(src, m):
    if m is not None and m.valid:
        assert np.all(np.isfinite(m.y)) and np.all(np.abs(m.y) <= 10.0)


@FUZZ
@given(st.binary(max_size=400), st.sampled_from([(3, 0), (4, 1)]))
def test_natnet_handler_survives_random_payloads(payload, version):
    src = _source(version)
    m, dt = _timed(src, struct.pack("<HH", 7, len(payload)) + payload)
    _check_accepted(src, m)
    assert dt < BOUND


@FUZZ
@given(st.integers(1, 2**31), st.lists(st.floats(-5, 5, width=32), min_size=3, max_size=3),
       st.sampled_from([(3, 0), (4, 1)]), st.data())
def test_natnet_handler_survives_mutated_frames(frame, pos, version, data):
    """A real frame with one uint32 overwritten by a huge count, or bytes flipped, or truncated."""
    pkt = bytearray(encode_frame(frame, {1: pos}, version))
    kind = data.draw(st.sampled_from(["count", "flip", "truncate"]))
    src = _source(version)
    if kind == "count":
        off = data.draw(st.integers(4, len(pkt) - 4))
        pkt[off:off + 4] = struct.pack("<I", data.draw(st.sampled_from([0xFFFFFFF0, 0x7FFFFFFF, 65536, 4096])))
    elif kind == "flip":
        for off in data.draw(st.lists(st.integers(4, len(pkt) - 1), min_size=1, max_size=8)):
            pkt[off] ^= 0xFF
    else:
        cut = data.draw(st.integers(4, len(pkt) - 1))
        pkt = pkt[:cut]
        pkt[2:4] = struct.pack("<H", cut - 4)       # a consistent header: only the body is short
    m, dt = _timed(src, bytes(pkt))
    if kind == "truncate":
        assert m is None                            # a truncated frame is never a frame
    _check_accepted(src, m)
    assert dt < BOUND


def test_natnet_handler_time_per_packet_is_measured():
    """The decode times the source keeps for benchmarks are there and bounded by the budget logic."""
    src = _source()
    rng = np.random.default_rng(0)
    for _ in range(200):
        src.handle(struct.pack("<HH", 7, 200) + rng.bytes(200), 0.0)
    assert len(src.decode_times) == 200
    assert max(src.decode_times) < BOUND
    assert src.stats["packets"] == 200 and src.stats["accepted"] + src.stats["malformed"] \
        + src.stats["over_budget"] + src.stats["ignored"] + src.stats["parser_errors"] == 200


@pytest.mark.parametrize("version", [(3, 0), (4, 1)])
def test_frame_cut_short_of_its_unparsed_tail_is_refused(version):
    """Found by the fuzzer: a 4.1 frame cut by 4 bytes (header made consistent) decoded as a frame,
    because the parser never reads the last 8 suffix bytes; the unread length is now checked."""
    full = bytearray(encode_frame(1, {1: [0.0, 0.0, 0.0]}, version))
    src = _source(version)
    assert src.handle(bytes(full), 0.0) is not None
    cut = full[:-4]
    cut[2:4] = struct.pack("<H", len(cut) - 4)
    assert _source(version).handle(bytes(cut), 0.0) is None
