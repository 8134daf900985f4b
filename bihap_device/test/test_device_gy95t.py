"""GY-95T UART decoder: frame layout and scales, commands, resynchronisation, a fuzz test of
>= 10^5 mutated frames (no exception, no corrupted frame accepted for the error classes an
8-bit sum can catch, every bad one counted; the residual of multi-byte corruption measured),
and the ImuSample stream the bridge folds into its orientation estimate."""

import math
import random

import pytest

from bihap_device import gy95t as g
from bihap_device import quaternion as qt
from bihap_device.orientation import OrientationEstimator
from bihap_device.sensors import GRAVITY, ImuModel, ImuParams


def _frames(n, seed=0, yaw_rate=0.5, tilt=True):
    imu = ImuModel(ImuParams(), random.Random(seed))
    out = []
    for k in range(n):
        t = k / 200.0
        q = qt.from_euler(yaw_rate * t, 0.2 * math.sin(t) * tilt, 0.1 * math.cos(2 * t) * tilt)
        out.append(g.encode_frame(g.frame_from_imu(imu.sample(q, 0.005), temperature=20.0 + k % 50)))
    return out


def test_frame_layout_scales_and_checksum_by_hand():
    raw = bytearray(g.HEADER + bytes(35))
    def put(offset, value):
        raw[offset:offset + 2] = int(value).to_bytes(2, "little", signed=True)
    put(4, 8192)      # accel x: 8192 * 4/65536 * 2^3 = 4 g at +-16 g
    put(8, -1024)     # accel z: -1024 * 4/65536 * 8 = -0.5 g
    put(10, 16384)    # gyro x: 16384 * 500/65536 * 8 = 1000 deg/s
    put(16, -4500)    # roll -45.00 deg
    put(20, 18000)    # yaw 180.00 deg
    raw[22] = 0x5A    # register 0x1A, kept raw
    put(23, 2537)     # 25.37 degC
    put(25, 16384)    # mag x: 1.0 (range 0)
    put(31, 10000)    # Q0 = w = 1
    raw.append(sum(raw) & 0xFF)
    assert len(raw) == g.FRAME_LEN == 40
    d = g.Gy95tDecoder(cross_check=False)
    (f,) = d.feed(bytes(raw))
    assert f.accel == (4.0, 0.0, -0.5) and f.gyro == (1000.0, 0.0, 0.0)
    assert (f.roll, f.pitch, f.yaw) == (-45.0, 0.0, 180.0) and f.reg_1a == 0x5A
    assert f.temperature == pytest.approx(25.37) and f.mag == (1.0, 0.0, 0.0) and f.quat == (1.0, 0.0, 0.0, 0.0)
    s = f.to_imu_sample()
    assert s.accel_x == pytest.approx(4 * GRAVITY) and s.gyro_x == pytest.approx(math.radians(1000))
    assert (s.quat_x, s.quat_y, s.quat_z, s.quat_w, s.flags) == (0.0, 0.0, 0.0, 1.0, 1)
    # the cross-check sees roll -45 deg against a level quaternion
    assert g.consistency_problem(f).startswith("quaternion tilt")


def test_commands_and_the_module_echo():
    assert g.rate_command(200) == bytes.fromhex("a4060203af")
    assert g.rate_command(100) == bytes.fromhex("a4060202ae")  # the ESP32 firmware's "100 Hz" command
    assert g.continuous_output_command() == bytes.fromhex("a4060300ad")
    assert g.Ranges(gyro=3, accel=2, mag=0).register_value() == 0x8B
    with pytest.raises(ValueError):
        g.rate_command(400)
    module = g.Gy95tModule(rate=200.0)
    echo = module.receive(b"\x00junk" + g.rate_command(50) + g.Ranges(gyro=1, accel=0).command())
    assert echo == g.rate_command(50) + g.Ranges(gyro=1, accel=0).command()
    assert module.rate == 50.0 and module.ranges == g.Ranges(gyro=1, accel=0)
    d = g.Gy95tDecoder()
    frames = _frames(2)
    assert len(d.feed(frames[0] + echo + frames[1])) == 2 and d.stats.echoes == 2 and d.stats.dropped == 0


def test_round_trip_within_quantisation_and_any_chunking():
    imu = ImuModel(ImuParams(), random.Random(3))
    fields = imu.sample(qt.from_euler(1.0, -0.3, 0.4), 0.005)
    frame = g.frame_from_imu(fields)
    stream = b"".join(_frames(20)) + g.encode_frame(frame)
    for chunk in (1, 3, 39, 40, 41, 1000):
        d = g.Gy95tDecoder()
        out = [f for i in range(0, len(stream), chunk) for f in d.feed(stream[i:i + chunk])]
        assert len(out) == 21 and d.stats.dropped == 0
    s = out[-1].to_imu_sample()
    assert s.gyro_z == pytest.approx(fields["gyro_z"], abs=1.1e-3)  # one LSB at +-2000 deg/s
    assert s.accel_z == pytest.approx(fields["accel_z"], abs=0.005)
    assert (s.quat_x, s.quat_y, s.quat_z, s.quat_w) == pytest.approx(
        (fields["quat_x"], fields["quat_y"], fields["quat_z"], fields["quat_w"]), abs=1e-4)


def test_resynchronises_after_garbage_without_skipping_a_frame():
    rng = random.Random(5)
    frames = _frames(200, seed=1)
    stream, expect = bytearray(), []
    for f in frames:
        if rng.random() < 0.5:
            junk = bytes(rng.choice((0xA4, 0x03, 0x08, 0x23, rng.randrange(256))) for _ in range(rng.randrange(1, 60)))
            stream += junk
        stream += f
        expect.append(f)
    d = g.Gy95tDecoder()
    out = d.feed(bytes(stream))
    assert [g.encode_frame(o) for o in out] == expect  # every frame, none invented
    assert d.stats.frames == 200 and d.stats.resyncs >= 1


def _mutate(rng, frame, kind):
    b = bytearray(frame)
    if kind == "substitute":  # one byte replaced by any other value
        i = rng.randrange(len(b))
        b[i] = (b[i] + rng.randrange(1, 256)) & 0xFF
    elif kind == "bitflips":  # 1..8 bit errors in one byte
        i = rng.randrange(len(b))
        b[i] ^= rng.randrange(1, 256)
    elif kind == "drop":  # a byte lost (UART overrun)
        del b[rng.randrange(len(b))]
    elif kind == "insert":  # a spurious byte
        b.insert(rng.randrange(len(b) + 1), rng.randrange(256))
    elif kind == "truncate":  # cut short (reconnect, buffer reset)
        del b[rng.randrange(1, len(b)):]
    elif kind == "multi":  # 2..6 bytes replaced independently
        for i in rng.sample(range(len(b)), rng.randrange(2, 7)):
            b[i] = (b[i] + rng.randrange(1, 256)) & 0xFF
    return bytes(b)


SINGLE_ERROR_KINDS = ("substitute", "bitflips", "drop", "insert", "truncate")


def test_fuzz_100k_mutated_frames():
    """Stream good and mutated frames alternately through one decoder: it never raises; it
    accepts no frame that was not sent intact for the single-error classes (a byte changed,
    bits flipped, a byte dropped or inserted, a frame cut short); every mutated frame it does not
    deliver is counted; the good frame after each is never lost. For 2..6 independently
    corrupted bytes, what the 8-bit sum lets through the cross-checks still catch in part: the
    residual is measured and bounded."""
    rng = random.Random(20261215)
    pool = _frames(400, seed=2)
    # a frame whose checksum is 0xA4 is held until 3 more bytes arrive (test below): not a follower
    followers = [f for f in pool if f[-1] != g.ADDRESS]
    d = g.Gy95tDecoder()
    n_single = accepted_single = 0
    n_multi = accepted_multi = 0
    for k in range(105_000):
        kind = SINGLE_ERROR_KINDS[k % 5] if k % 21 else "multi"
        original = pool[k % len(pool)]
        mutated = _mutate(rng, original, kind)
        follow = followers[k % len(followers)]
        before = d.stats.dropped
        out = d.feed(mutated)
        out += d.feed(follow)
        # the intact frame after the mutated one always comes out, last
        assert out and g.encode_frame(out[-1]) == follow, (kind, mutated.hex())
        extra = out[:-1]
        corrupted = [f for f in extra if g.encode_frame(f) != original]
        if kind == "multi":
            n_multi += 1
            accepted_multi += bool(corrupted)
        else:
            n_single += 1
            accepted_single += bool(corrupted)
            assert not corrupted, (kind, original.hex(), mutated.hex())
        if not extra and mutated != original:
            assert d.stats.dropped > before, (kind, mutated.hex())  # every bad one counted
    assert n_single + n_multi >= 100_000
    assert accepted_single == 0
    # the 8-bit sum alone would pass ~1/256 of the multi-byte corruptions
    print(f"multi-byte corruptions accepted: {accepted_multi} of {n_multi} "
          f"({accepted_multi / n_multi:.2e}; the sum alone ~{1 / 256:.2e})")
    assert accepted_multi / n_multi < 0.5 / 256


def test_stream_gives_imu_samples_the_orientation_estimator_follows():
    yaw_rate = 0.5
    stream = g.Gy95tImuStream(rate=200.0)
    samples = stream.feed(b"".join(_frames(400, seed=4, yaw_rate=yaw_rate)))
    assert len(samples) == 400
    assert [s.seq for s in samples[:3]] == [0, 1, 2] and samples[1].stamp_us == 5000
    est = OrientationEstimator(calibration_time=0.5)
    yaws = [est.update(s).yaw for s in samples]
    # fused quaternion: recentred at the first sample, then follows the hand's yaw
    assert yaws[-1] == pytest.approx(yaw_rate * 399 / 200.0, abs=0.02)
    # gyro path: the bridge's bias calibration applies (the first 0.5 s must be still)
    still = g.Gy95tImuStream(rate=200.0, use_quaternion=False)
    s2 = still.feed(b"".join(_frames(300, seed=4, yaw_rate=0.0, tilt=False)))
    est2 = OrientationEstimator(calibration_time=0.5)
    last = [est2.update(s) for s in s2][-1]
    assert last.source == "gyro" and last.calibrated


def test_a_checksum_of_0xa4_waits_for_three_bytes_to_tell_a_lost_byte():
    pool = [f for f in _frames(3000, seed=6) if f[-1] == g.ADDRESS]
    assert pool, "no frame with checksum 0xa4 in the sample"
    frame, nxt = pool[0], _frames(1, seed=7)[0]
    d = g.Gy95tDecoder()
    assert d.feed(frame) == []  # held: is the 0xa4 a checksum or the next frame's start?
    out = d.feed(nxt)
    assert [g.encode_frame(f) for f in out] == [frame, nxt]
    # a frame that lost a byte, whose sum happens to equal 0xa4, followed by a frame: the short
    # frame is refused (counted), the next one decoded
    body = bytearray(g.HEADER + bytes(35))
    body[30] = (0xA4 - sum(body[:30]) - sum(body[31:])) & 0xFF  # sum of 39 bytes == 0xa4 ...
    short = bytes(body[:39])                                     # ... and its checksum byte lost
    assert g.checksum(short) == g.ADDRESS
    d = g.Gy95tDecoder(cross_check=False)
    out = d.feed(short + nxt)
    assert [g.encode_frame(f) for f in out] == [nxt] and d.stats.bad_checksum == 1
