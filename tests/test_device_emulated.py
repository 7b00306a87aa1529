"""The USB driver's own code against the byte-level emulated Falcon: conformance, firmware
upload and its failures, homing, and every link fault ending in a clear error."""

from __future__ import annotations

import numpy as np
import pytest

from falconlfd.clock import FakeClock
from falconlfd.device import (
    DeviceDisconnectedError,
    FalconDevice,
    FirmwareImageError,
    FirmwareUploadError,
    HandshakeError,
    HomingError,
    LinkStalledError,
    emulated_falcon,
)
from falconlfd.device import protocol as P
from falconlfd.device.emulated import EmulatedFalconLink
from falconlfd.device.firmware import dummy_firmware, load_firmware
from falconlfd.plant import check_plant
from falconlfd.sim import FalconSimulator


@pytest.fixture
def no_firmware_config(tmp_path, monkeypatch):
    """No firmware configured anywhere (environment and config directory cleared)."""
    monkeypatch.delenv("FALCONLFD_FIRMWARE", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    return tmp_path


def test_conformance_simulator():
    check_plant(FalconSimulator(seed=0))


def test_conformance_emulated_virtual_time():
    check_plant(emulated_falcon(seed=0))


def test_conformance_emulated_real_time():
    dev = emulated_falcon(realtime=True, homed=True, seed=0)
    assert dev.realtime
    check_plant(dev)


def test_upload_follows_the_sequence_and_boots():
    dev = emulated_falcon(seed=0)
    link = dev.link
    assert link.mode == "loader"
    r = dev.reset()
    assert link.mode == "firmware"
    assert link.uploads == 1 and link.handshakes >= 1
    assert bytes(link.image) == dummy_firmware()
    # normal mode as libnifalcon sets it
    assert link.latency_ms == P.NORMAL_LATENCY_MS and link.baud == P.NORMAL_BAUD
    assert r.homed and r.t == 0.0
    # a second reset reuses the running firmware
    dev.reset()
    assert link.uploads == 1
    dev.close()
    assert link.closed


def test_running_firmware_is_not_uploaded_again():
    link = EmulatedFalconLink(FalconSimulator(seed=0), firmware_loaded=True, homed=True)
    dev = FalconDevice(link, firmware=None, realtime=False)  # no image needed
    dev.reset()
    assert link.uploads == 0
    dev.close()


def test_missing_image_is_a_clear_error(no_firmware_config):
    link = EmulatedFalconLink(FalconSimulator(seed=0))
    dev = FalconDevice(link, firmware=None, realtime=False)
    with pytest.raises(FirmwareImageError, match=r"FALCONLFD_FIRMWARE.*firmware\.bin|--firmware"):
        dev.reset()
    # nothing was ever commanded in normal mode
    assert not link.commands


def test_image_lookup_order(no_firmware_config, monkeypatch):
    tmp = no_firmware_config
    with pytest.raises(FirmwareImageError, match="no firmware image configured"):
        load_firmware()
    cfg = tmp / "config" / "falconlfd" / "firmware.bin"
    cfg.parent.mkdir(parents=True)
    cfg.write_bytes(dummy_firmware(seed=1))
    assert load_firmware() == dummy_firmware(seed=1)
    env = tmp / "env.bin"
    env.write_bytes(dummy_firmware(seed=2))
    monkeypatch.setenv("FALCONLFD_FIRMWARE", str(env))
    assert load_firmware() == dummy_firmware(seed=2)
    explicit = tmp / "x.bin"
    explicit.write_bytes(dummy_firmware(seed=3))
    assert load_firmware(explicit) == dummy_firmware(seed=3)
    monkeypatch.setenv("FALCONLFD_FIRMWARE", str(tmp / "nope.bin"))
    with pytest.raises(FirmwareImageError, match="names no file"):
        load_firmware()


def test_wrong_images_are_refused(tmp_path):
    small = tmp_path / "small.bin"
    small.write_bytes(b"\x00" * 100)
    with pytest.raises(FirmwareImageError, match="100 bytes"):
        load_firmware(small)
    page = tmp_path / "page.bin"
    page.write_bytes(b"<!DOCTYPE html><html>" + b" " * 5000)
    with pytest.raises(FirmwareImageError, match="HTML"):
        load_firmware(page)
    with pytest.raises(FirmwareImageError, match="does not exist"):
        load_firmware(tmp_path / "missing.bin")


def test_image_that_does_not_boot():
    # the loader takes the upload, but the image is not the firmware: the device stays silent
    dev = emulated_falcon(seed=0, firmware=dummy_firmware(seed=9),
                          link_options={"expected_image": dummy_firmware(seed=0)})
    with pytest.raises(HandshakeError, match="does not answer in normal mode"):
        dev.reset()
    assert dev.link.mode == "crashed"
    assert not dev.link.commands


def test_failed_handshake():
    dev = emulated_falcon(seed=0, link_options={"handshake": False})
    with pytest.raises(HandshakeError, match="did not answer its handshake"):
        dev.reset()
    assert not dev.link.commands


def test_corrupted_echo_is_retried_then_fails():
    dev = emulated_falcon(seed=0)
    dev.link.inject("corrupt_echo", n=1)
    dev.reset()  # one bad echo: the second attempt succeeds
    assert dev.link.mode == "firmware"
    assert dev.link.reopens == 1  # the link was closed and reopened between the two loads
    dev = emulated_falcon(seed=0)
    dev.link.inject("corrupt_echo", n=1000)
    with pytest.raises(FirmwareUploadError, match="echo mismatch") as exc:
        dev.reset()
    # libnifalcon's tools: up to 10 whole loads, closing and reopening between them
    assert dev.link.reopens == 9
    assert any("10 whole firmware loads" in note for note in exc.value.__notes__)


def test_guided_homing_with_leds():
    messages = []
    dev = emulated_falcon(seed=0, notify=messages.append)
    r = dev.reset()
    assert r.homed
    assert any("pull the grip fully out" in m for m in messages)
    infos = [c.info for c in dev.link.commands]
    homing = [i for i in infos if i & P.HOMING_MODE]
    assert homing, "homing mode was never requested"
    leds = [i & P.LED_MASK for i in homing if i & P.LED_MASK]
    assert leds[0] == P.LED_RED and P.LED_BLUE in leds  # red: none homed; blue: some
    # libnifalcon's rule, the default: the homing-mode bit stays set in every packet
    assert all(i & P.HOMING_MODE for i in infos)
    assert infos[-1] & P.LED_MASK == P.LED_GREEN
    assert dev.step(np.zeros(3)).homed


def test_homing_bit_only_while_homing_is_an_option():
    # Novint's driver clears the bit after homing. A firmware that reports the homed flags
    # only under the bit (libnifalcon's notes) then reads un-homed: the driver keeps its
    # own record that homing finished, so the readings stay homed
    for model in ("libnifalcon", "latched"):
        dev = emulated_falcon(seed=0, homing_bit="while_homing", link_options={"homing_model": model})
        r = dev.reset()
        infos = [c.info for c in dev.link.commands]
        assert any(i & P.HOMING_MODE for i in infos)
        assert not infos[-1] & P.HOMING_MODE
        assert r.homed and dev.step(np.zeros(3)).homed
        status = P.decode_status(bytes(dev.link._out)) if dev.link._out else None
        assert status is None  # every reply was read
    with pytest.raises(ValueError, match="homing_bit"):
        emulated_falcon(seed=0, homing_bit="never")


def test_emulated_firmware_models_of_the_homing_bit():
    # libnifalcon model: homed flags only in replies to packets with the bit; latched: always
    for model, flags_without_bit in (("libnifalcon", 0), ("latched", P.HOMED_ALL)):
        link = EmulatedFalconLink(FalconSimulator(seed=0), firmware_loaded=True, homed=True,
                                  homing_model=model)
        link.set_baudrate(P.NORMAL_BAUD)
        link.write(P.encode_command((0, 0, 0), P.HOMING_MODE))
        assert P.decode_status(link.read(16, 0.0))[3] & P.HOMED_ALL == P.HOMED_ALL
        link.write(P.encode_command((0, 0, 0), 0))
        assert P.decode_status(link.read(16, 0.0))[3] & P.HOMED_ALL == flags_without_bit


def test_homing_required_or_skipped_or_timed_out():
    dev = emulated_falcon(seed=0, homing="require")
    with pytest.raises(HomingError, match="not homed"):
        dev.reset()
    dev = emulated_falcon(seed=0, homing="skip")
    assert not dev.reset().homed
    dev = emulated_falcon(seed=0, homing_timeout=0.1, link_options={"homing_time": 5.0})
    with pytest.raises(HomingError, match="did not finish"):
        dev.reset()


def test_unhomed_counts_are_relative_until_homed():
    dev = emulated_falcon(seed=0, homing="skip")
    r = dev.reset()
    assert r.ticks == (0, 0, 0)  # counters start where the grip is at power-up
    dev.home()
    assert dev.step(np.zeros(3)).ticks != (0, 0, 0)


def _ready(**kw):
    dev = emulated_falcon(seed=0, homed=True, reply_timeout=0.002, **kw)
    dev.reset()
    return dev


@pytest.mark.parametrize("mode", ["frame", "nibble", "truncate", "junk"])
def test_corrupted_reply_is_dropped_and_recovered(mode):
    dev = _ready()
    dev.step(np.zeros(3))
    dev.link.inject("corrupt", n=1, mode=mode)
    r = dev.step(np.array([10.0, 0, 0]))
    assert dev.stats.malformed >= 1
    assert dev.stats.missed == 1  # the corrupted reply cost one re-send
    assert r.homed
    r2 = dev.step(np.zeros(3))
    assert r2.t > r.t


def test_dropped_reply_is_resent():
    dev = _ready()
    dev.link.inject("drop", n=2)
    dev.step(np.array([5.0, 5.0, 5.0]))
    assert dev.stats.missed == 2
    # the re-sent commands reached the device (a command is never silently skipped)
    assert [c.forces for c in list(dev.link.commands)[-3:]] == [(-5, -5, -5)] * 3


def test_stalled_link_raises_and_writes_zero():
    dev = _ready()
    dev.step(np.array([300.0, 300.0, 300.0]))
    dev.link.inject("stall")
    with pytest.raises(LinkStalledError, match=r"no valid reply for 3 packets.*zero torque was sent"):
        dev.step(np.array([300.0, 300.0, 300.0]))
    assert dev.link.commands[-1].zero


def test_a_stalled_link_says_each_wait_as_it_is():
    # the default reply_timeout, 1.5 ms a packet (the message read "2 ms each")
    dev = emulated_falcon(seed=0, homed=True)
    dev.reset()
    dev.step(np.zeros(3))
    dev.link.inject("stall")
    with pytest.raises(LinkStalledError, match=r"no valid reply for 3 packets in a row \(1\.5 ms each;"):
        dev.step(np.array([300.0, 300.0, 300.0]))


def test_unplug_raises_and_tries_zero():
    dev = _ready()
    dev.step(np.array([300.0, 0.0, 0.0]))
    dev.link.inject("unplug")
    with pytest.raises(DeviceDisconnectedError, match=r"unplugged.*switch off the Falcon's power supply"):
        dev.step(np.array([300.0, 0.0, 0.0]))
    dev.close()  # never raises on a vanished device
    zeros = [P.decode_command(w)[:3] for w in dev.link.lost_writes if P.is_packet(w, 0x0F)]
    assert zeros[-1] == (0, 0, 0)


def test_schedule_fault_in_simulated_time():
    dev = _ready()
    t_fault = dev.link.t + 0.05
    dev.link.schedule(t_fault, "stall")
    with pytest.raises(LinkStalledError):
        for _ in range(200):
            dev.step(np.zeros(3))
    assert abs(dev.link.commands[-1].t - t_fault) < 0.01


def test_power_cycle_mid_session_is_a_clear_error():
    dev = _ready()
    dev.link.inject("power_cycle")  # firmware gone: the device stays silent
    with pytest.raises(LinkStalledError):
        dev.step(np.zeros(3))


def test_torque_reaches_the_physics_with_the_model_sign():
    # the emulated link converts the firmware command back with the same constants
    dev = _ready()
    dev.step(np.array([123.0, -45.0, 6.0]))
    assert np.allclose(dev.link.truth()["tau"], [123.0, -45.0, 6.0])


# ---- regression tests: each pins a defect of the exchange ------------------------------
def _guarded(fn, limit=5000):
    """Wrap a link's read so that a driver looping without end fails the test instead."""
    calls = [0]

    def read(n, timeout):
        calls[0] += 1
        if calls[0] > limit:
            raise RuntimeError(f"the driver is still reading after {limit} reads: unbounded loop")
        return fn(n, timeout)

    return read


def test_garbage_stream_cannot_hang_an_exchange():
    # a link that streams bytes which never form a packet used to keep _read_packet reading
    # forever (inside the safety layer's lock, with the last torque applied); then it was
    # bounded in time only, so the number of reads depended on the machine's speed. Now an
    # attempt is bounded in bytes: on a clock that never moves, the count of reads is exact.
    clock = FakeClock()
    dev = emulated_falcon(seed=0, homed=True, realtime=True, clock=clock)
    dev.reset()
    dev.step(np.array([300.0, 300.0, 300.0]))
    reads = []

    def garbage(n, timeout):
        reads.append(n)
        return b"\x00" * n

    dev.link.read = _guarded(garbage)
    t_before = clock.now()
    with pytest.raises(LinkStalledError, match="zero torque was sent"):
        dev.step(np.array([300.0, 300.0, 300.0]))
    assert dev.link.commands[-1].zero
    assert clock.now() == t_before  # no time passed: the bound is the bytes, not a deadline
    # each attempt waits for one packet: it reads (1 + junk_packets) packets' worth of bytes
    budget = (dev.retries + 1) * (1 + dev.junk_packets) * P.PACKET_SIZE
    assert sum(reads) == budget
    assert len(reads) <= budget // P.PACKET_SIZE


def test_packet_flood_after_a_resend_cannot_hang_an_exchange():
    # after a re-send the driver keeps the newest of the packets already there; a link
    # that floods valid packets used to keep that drain going forever
    dev = _ready()
    link = dev.link
    real = link.read
    n0 = len(link.commands)
    flood = bytearray()

    def read(n, timeout):
        if len(link.commands) - n0 < 2:
            return real(n, timeout)  # the first reply is dropped: nothing there
        while len(flood) < n:
            flood.extend(P.encode_status((1, 2, 3), P.HOMED_ALL))
        out = bytes(flood[:n])
        del flood[:n]
        return out

    link.inject("drop", n=1)
    link.read = _guarded(read, limit=20)  # a handful of reads, whatever the flood
    r = dev.step(np.array([5.0, 5.0, 5.0]))
    assert r.ticks == (1, 2, 3)
    # the re-send's reply, and the one packet the host held already behind it
    assert dev.stats.missed == 1 and dev.stats.stale == 1


def test_usb_error_in_an_exchange_sends_zero():
    # a USB error (not an unplug) after the command went out used to leave that command
    # applied: now the zero packet follows at once
    from falconlfd.device import TransportError

    dev = _ready()
    dev.step(np.array([300.0, 300.0, 300.0]))

    def fail(n, timeout):
        raise TransportError("emulated Falcon: USB read failed (timeout)")

    dev.link.read = fail
    with pytest.raises(TransportError, match="USB read failed") as exc:
        dev.step(np.array([300.0, 300.0, 300.0]))
    assert dev.link.commands[-1].zero
    assert any("zero torque was sent" in note for note in exc.value.__notes__)


@pytest.mark.parametrize("tau", [[np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [1.0, 2.0]])
def test_refused_command_replaces_the_previous_one_with_zero(tau):
    # a non-finite (or short) command is never sent, but the previous torque used to stay
    dev = _ready()
    dev.step(np.array([300.0, 300.0, 300.0]))
    with pytest.raises((ValueError, IndexError)):
        dev.step(np.array(tau))
    assert dev.link.commands[-1].zero


def _fresh(dev):
    """The encoder counts of the newest reply the emulated device sent."""
    return tuple(int(v) for v in dev.link._reading.ticks)


def test_a_late_reply_does_not_leave_the_readings_behind():
    # the driver used to take the oldest buffered packet: after one late reply every later
    # reading was one exchange old, for good. It keeps the newest and counts the lag
    dev = _ready()
    for _ in range(3):
        dev.step(np.array([40.0, -30.0, 20.0]))
    dev.link.inject("late", n=1)  # virtual time: it arrives after the next command
    r = dev.step(np.array([40.0, -30.0, 20.0]))
    assert r.ticks == _fresh(dev)
    assert dev.stats.stale == 1 and dev.stats.lagged == 1 and dev.stats.missed == 1
    for _ in range(20):  # the grip moves under the torque: a reading one exchange old would differ
        r = dev.step(np.array([400.0, -300.0, 200.0]))
        assert r.ticks == _fresh(dev)
    assert dev.stats.stale == 1 and dev.stats.lost == 0


def test_late_replies_in_real_time_on_a_fake_clock():
    clock = FakeClock()
    dev = emulated_falcon(seed=0, homed=True, realtime=True, clock=clock,
                          link_options={"reply_latency": 0.0002})
    dev.reset()
    dev.step(np.zeros(3))
    # 1 ms late: within the 1.5 ms reply timeout, no re-send
    dev.link.inject("late", delay=0.001)
    t0 = clock.now()
    r = dev.step(np.array([100.0, 0.0, 0.0]))
    assert clock.now() - t0 == pytest.approx(0.0012, abs=1e-9) and dev.stats.missed == 0
    assert r.ticks == _fresh(dev)
    # 2.5 ms late: the command is re-sent at 1.5 ms; the late reply and the re-send's come
    # together (nothing overtakes a late reply on the wire), 2.7 ms after the first send
    dev.link.inject("late", delay=0.0025)
    t0 = clock.now()
    r = dev.step(np.array([100.0, 0.0, 0.0]))
    assert clock.now() - t0 == pytest.approx(0.0027, abs=1e-9)
    assert dev.stats.missed == 1 and dev.stats.stale == 1 and r.ticks == _fresh(dev)
    for _ in range(5):
        assert dev.step(np.array([100.0, 0.0, 0.0])).ticks == _fresh(dev)
    assert dev.stats.stale == 1 and dev.stats.lost == 0


def test_firmware_answer_may_take_a_second_after_the_upload():
    # libnifalcon polls for about 1 s after an upload; the driver used to give up after 50 ms
    clock = FakeClock()
    dev = emulated_falcon(seed=0, realtime=True, homed=True, clock=clock,
                          hand=lambda t: np.array([0.0, 0.0, 0.11]))  # a hand holds the grip meanwhile
    link = dev.link
    boot = link._boot

    def slow_boot():
        boot()
        link.stalled = True  # the firmware starts answering 0.6 s after it boots
        t_ready = clock.now() + 0.6
        real_read = link.read

        def read(n, timeout):
            if link.stalled and clock.now() + timeout >= t_ready:
                link.stalled = False
            return real_read(n, timeout)

        link.read = read

    link._boot = slow_boot
    dev.reset()
    assert link.mode == "firmware" and link.uploads == 1
    assert clock.now() >= 0.6


def test_a_reading_that_may_be_an_older_reply_is_not_fresh():
    # after a re-send the reply taken may be the first send's, sampled a timeout earlier
    # than it arrived: Reading.fresh says so, and the controller keeps its rate over it
    dev = _ready()
    assert dev.step(np.zeros(3)).fresh
    dev.link.inject("drop", n=1)
    assert not dev.step(np.zeros(3)).fresh  # the re-send's
    # the next exchange waits for the first send's reply too (it never comes: counted lost)
    assert not dev.step(np.zeros(3)).fresh and dev.stats.lost == 1
    assert dev.step(np.zeros(3)).fresh
    dev.link.inject("late", n=1)  # virtual time: it arrives with the re-send's reply
    assert not dev.step(np.zeros(3)).fresh
    assert dev.step(np.zeros(3)).fresh


def test_physics_follows_the_clock_in_real_time():
    # a real Falcon moves in real time: a command on time steps the physics one period, a
    # late one the periods it missed, commands bunched behind it none; a long gap pauses
    clock = FakeClock()
    dev = emulated_falcon(seed=0, homed=True, realtime=True, clock=clock,
                          link_options={"reply_latency": 0.0002})
    dev.reset()
    sim = dev.link.sim
    tau = np.zeros(3)

    def at(t):
        clock.advance(t - clock.now())
        dev.step(tau)
        return round(sim.t / sim.dt)

    t0 = clock.now() + 0.1
    k0 = at(t0)  # after a gap over MAX_CATCH_UP: the physics resumes here, one period
    assert [at(t0 + 0.001 * i) - k0 for i in (1, 2, 3)] == [1, 2, 3]  # on time: one each
    assert at(t0 + 0.0066) - k0 == 7  # 3.6 ms late: the periods due since (to the nearest)
    skipped = dev.link.physics_skipped
    assert at(t0 + 0.0069) - k0 == 7 and dev.link.physics_skipped == skipped + 1  # bunched: none
    assert at(t0 + 0.008) - k0 == 8
    assert at(t0 + 0.5) - k0 == 9  # a gap over MAX_CATCH_UP: the physics paused, one period
    assert at(t0 + 0.501) - k0 == 10
    virtual = _ready()  # virtual time: one period per command, as always
    n = round(virtual.link.sim.t / virtual.link.sim.dt)
    virtual.step(tau)
    virtual.step(tau)
    assert round(virtual.link.sim.t / virtual.link.sim.dt) == n + 2
