"""Pose sources on loopback: NatNet 3.0 and 4.1 against the fake Motive server, and the generic UDP stream."""
from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from softkoop.hardware import (ControlLoop, FakeClock, FakeNatNetServer, HardwareFault, LoopSettings, NatNetSource,
                               SimRig, UdpPoseSource, encode_pose)
from softkoop.hardware.fake_natnet import encode_frame
from softkoop.hardware.playback import Playback


def wait_for(pred, timeout=10.0):      # generous: a loaded host may deliver a datagram seconds late
    t = time.monotonic() + timeout
    while time.monotonic() < t:
        if pred():
            return True
        time.sleep(0.005)
    return False


@pytest.fixture(params=[(3, 0), (4, 1)], ids=["natnet3.0", "natnet4.1"])
def natnet(request):
    srv = FakeNatNetServer(version=request.param).start()
    src = NatNetSource(command_port=srv.command_port, rigid_body_id=2, components=(0, 2))
    src.open()
    yield srv, src
    src.close()
    srv.stop()


@pytest.mark.timeout(30)
def test_natnet_handshake_and_frames(natnet):
    srv, src = natnet
    assert tuple(src.protocol.components[:2]) == srv.version
    srv.send_frame(10, {1: [9, 9, 9], 2: [0.1, 0.2, 0.3]}, timestamp=1.5)
    assert wait_for(lambda: src.latest() is not None)
    m = src.latest()
    assert m.frame == 10 and m.valid and np.allclose(m.y, [0.1, 0.3], atol=1e-6)
    assert m.device_time == pytest.approx(1.5)


@pytest.mark.timeout(30)
def test_natnet_drops_repeated_out_of_order_truncated_and_garbage_packets(natnet):
    srv, src = natnet
    for f in (1, 2, 5, 3, 5):                     # a gap of 2, one out of order, one repeat
        srv.send_frame(f, {2: [f, 0, 0]})
    pkt = encode_frame(6, {2: [6, 0, 0]}, srv.version)
    srv.send_raw(pkt[:-7])                        # truncated
    srv.send_raw(pkt[:2] + b"\x00\x10" + pkt[4:])  # size field lies
    srv.send_raw(b"\x07\x00" + b"\xff" * 60)       # garbage
    srv.send_raw(pkt[:4] + b"\xff" * (len(pkt) - 4))
    srv.send_frame(7, {2: [7, 0, 0]})
    assert wait_for(lambda: src.stats["packets"] >= 10)
    m = src.latest()
    assert m.frame == 7 and m.y[0] == 7.0
    st = src.stats
    assert st["accepted"] == 4 and st["repeated"] == 1 and st["out_of_order"] == 1
    assert st["gap_frames"] == 2 + 1              # 3, 4 missing after 2; 6 missing after 5
    assert st["malformed"] == 4


@pytest.mark.timeout(30)
@pytest.mark.parametrize("case", ["tracking_lost", "nan", "inf", "body_absent"])
def test_natnet_invalid_poses_are_flagged(natnet, case):
    srv, src = natnet
    if case == "tracking_lost":
        srv.send_frame(1, {2: [0.1, 0.2, 0.3]}, valid=False)
    elif case == "body_absent":
        srv.send_frame(1, {1: [0.1, 0.2, 0.3]})
    else:
        srv.send_frame(1, {2: [np.nan if case == "nan" else np.inf, 0, 0]})
    assert wait_for(lambda: src.latest() is not None)
    assert not src.latest().valid and src.stats["invalid"] == 1


@pytest.mark.timeout(30)
def test_natnet_absent_at_start_refuses_to_open():
    srv = FakeNatNetServer(answer_connect=False).start()
    try:
        src = NatNetSource(command_port=srv.command_port, connect_timeout=0.3)
        with pytest.raises(HardwareFault, match="did not answer"):
            src.open()
    finally:
        srv.stop()


@pytest.mark.timeout(30)
def test_natnet_keepalives_reach_the_server():
    srv = FakeNatNetServer().start()
    src = NatNetSource(command_port=srv.command_port, keepalive=0.05)
    try:
        src.open()
        assert wait_for(lambda: srv.keepalives >= 2)
    finally:
        src.close()
        srv.stop()


@pytest.mark.timeout(30)
def test_loop_refuses_to_start_when_the_tracker_is_silent():
    """Motion capture connected but sending no frames: the loop never writes a command."""
    clock = FakeClock()

    class P:
        Ts, n_outputs, n_inputs = 0.05, 3, 2
        u_bounds = (np.zeros(2), np.full(2, 10.0))

        def reset(self):
            return np.zeros(3)

        def step(self, u):
            return np.zeros(3)

    rig = SimRig(P(), clock)
    srv = FakeNatNetServer().start()
    try:
        src = NatNetSource(command_port=srv.command_port, clock=clock)
        with ControlLoop(20.0, rig.output, src, Playback(np.zeros((5, 2))), clock=clock,
                         settings=LoopSettings(watchdog_thread=False, startup_timeout=0.5)) as loop:
            with pytest.raises(HardwareFault, match="MEAS_MISSING"):
                loop.run(n_ticks=5)
    finally:
        srv.stop()
    assert not np.any(rig.output.history)


@pytest.mark.timeout(30)
def test_udp_pose_source_guards():
    src = UdpPoseSource(2)
    src.open()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        addr = ("127.0.0.1", src.port)
        for f in (1, 3, 2, 3):
            tx.sendto(encode_pose(f, f / 30, [0.01 * f, 0.02]), addr)
        tx.sendto(encode_pose(4, 0.1, [0.1, 0.2])[:-3], addr)        # truncated
        tx.sendto(b"XXXX" + bytes(30), addr)                          # garbage
        tx.sendto(encode_pose(5, 0.2, [0.1, 0.2, 0.3]), addr)         # wrong length
        tx.sendto(encode_pose(6, 0.2, [np.nan, 0.2]), addr)
        assert wait_for(lambda: src.stats["packets"] >= 8)
        st = src.stats
        assert st["accepted"] == 3 and st["out_of_order"] == 1 and st["repeated"] == 1
        assert st["malformed"] == 3 and st["invalid"] == 1
        assert src.latest().frame == 6 and not src.latest().valid
    finally:
        tx.close()
        src.close()


@pytest.mark.timeout(30)
def test_zmq_pose_source_receives_and_guards():
    import zmq

    from softkoop.hardware import ZmqPoseSource

    ctx = zmq.Context.instance()
    pub = ctx.socket(zmq.PUB)
    pub.setsockopt(zmq.LINGER, 0)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    src = ZmqPoseSource(2, f"tcp://127.0.0.1:{port}")
    src.open()
    try:
        frame = 0
        while src.latest() is None and frame < 400:      # a SUB socket misses what is sent before it joins
            frame += 1
            pub.send(encode_pose(frame, frame / 60, [0.01, 0.02]))
            time.sleep(0.005)
        assert src.latest() is not None
        assert wait_for(lambda: src.latest().frame == frame)   # frames still queued when it joined are in
        first = frame
        pub.send(encode_pose(first - 1, 0.0, [9.0, 9.0]))    # out of order
        pub.send(b"SKP1garbage")
        pub.send(encode_pose(first + 3, 0.5, [0.03, 0.04]))
        assert wait_for(lambda: src.latest().frame == first + 3)
        assert src.stats["out_of_order"] == 1 and src.stats["malformed"] == 1 and src.stats["gap_frames"] >= 2
        assert np.allclose(src.latest().y, [0.03, 0.04])
    finally:
        src.close()
        pub.close()
