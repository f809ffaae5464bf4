"""Transport rules of stickslip_fw.runtime.bus.

udp_multicast is only ever opened inside a private network namespace made by the test itself
(a subprocess under ``unshare -n``); in pytest's own namespace it must be refused without a
socket being created.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import can
import pytest
from hil_env import HostLoad, timing_claim
from stickslip_fw.runtime import bus as busmod
from stickslip_fw.runtime import netns
from stickslip_fw.runtime.bus import (
    DEFAULT_UDP_CHANNEL,
    BusUnavailable,
    in_private_netns,
    kernel_has_can,
    netns_status,
    open_bus,
)

HAS_CAN = kernel_has_can()
needs_can = pytest.mark.skipif(not HAS_CAN, reason="kernel lacks CAN (AF_CAN socket fails)")


def _has_vcan0() -> bool:
    return HAS_CAN and "vcan0" in busmod._interfaces()


# --------------------------------------------------------------------------- socketcan


@pytest.mark.skipif(
    not _has_vcan0(),
    reason="vcan0 is not configured (ip link add vcan0 type vcan)"
    if HAS_CAN
    else "kernel lacks CAN (AF_CAN socket fails)",
)
def test_socketcan_vcan0_round_trip() -> None:
    a = open_bus("socketcan", "vcan0")
    b = open_bus("socketcan", "vcan0")
    try:
        a.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
        m = b.recv(1.0)
        assert m is not None and m.arbitration_id == 0x123 and bytes(m.data) == b"\x01\x02"
        assert a.recv(0.05) is None  # no own echo by default
    finally:
        a.shutdown()
        b.shutdown()


@needs_can
def test_socketcan_missing_device_is_one_line() -> None:
    with pytest.raises(BusUnavailable) as info:
        open_bus("socketcan", "nosuchcan9")
    assert "\n" not in str(info.value) and "nosuchcan9" in str(info.value)


@pytest.mark.skipif(HAS_CAN, reason="this kernel has CAN; the no-AF_CAN path cannot be observed")
def test_socketcan_refused_without_af_can() -> None:
    assert kernel_has_can() is False
    with pytest.raises(BusUnavailable) as info:
        open_bus("socketcan", "vcan0")
    msg = str(info.value)
    assert "\n" not in msg and "no CAN support" in msg


def test_socketcan_refused_when_probe_says_no(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(busmod, "kernel_has_can", lambda: False)
    with pytest.raises(BusUnavailable, match="AF_CAN"):
        open_bus("socketcan", "can0")


# --------------------------------------------------------------------------- virtual


def test_virtual_pass_through_and_own_messages() -> None:
    a = open_bus("virtual", "t_bus_virtual")
    b = open_bus("virtual", "t_bus_virtual", receive_own_messages=True)
    try:
        a.send(can.Message(arbitration_id=0x80, data=b"\x07", is_extended_id=False))
        m = b.recv(0.5)
        assert m is not None and m.arbitration_id == 0x80 and m.is_rx
        assert a.recv(0.01) is None
        b.send(can.Message(arbitration_id=0x81, is_extended_id=False))
        own = b.recv(0.5)
        assert own is not None and own.arbitration_id == 0x81 and own.is_rx is False
        other = a.recv(0.5)
        assert other is not None and other.arbitration_id == 0x81
    finally:
        a.shutdown()
        b.shutdown()


# --------------------------------------------------------------------------- namespace guard


def _fake_proc(tmp: Path, ifaces: list[str], pid1: str | None, ancestors: dict[str, str]) -> Path:
    """/proc look-alike: ``pid1`` in {"same", "other", None (unreadable)}; ancestors pid->ns."""
    proc = tmp / "proc"
    (proc / "self" / "net").mkdir(parents=True)
    (proc / "self" / "ns").mkdir()
    head = "Inter-|   Receive\n face |bytes\n"
    (proc / "self" / "net" / "dev").write_text(head + "".join(f"  {i}: 0 0\n" for i in ifaces))
    own = proc / "self" / "ns" / "net"
    own.write_text("")
    chain = list(ancestors)
    (proc / "self" / "status").write_text(f"Name:\tx\nPPid:\t{chain[0] if chain else 0}\n")
    for k, pid in enumerate(chain):
        (proc / pid / "ns").mkdir(parents=True)
        if ancestors[pid] == "same":
            os.link(own, proc / pid / "ns" / "net")
        else:
            (proc / pid / "ns" / "net").write_text("")
        parent = chain[k + 1] if k + 1 < len(chain) else "0"
        (proc / pid / "status").write_text(f"PPid:\t{parent}\n")
    if pid1 is not None:
        (proc / "1" / "ns").mkdir(parents=True, exist_ok=True)
        if pid1 == "same":
            os.link(own, proc / "1" / "ns" / "net")
        else:
            (proc / "1" / "ns" / "net").write_text("")
    return proc


@pytest.mark.parametrize(
    ("ifaces", "pid1", "ancestors", "expected", "why"),
    [
        (["lo", "eth0"], "other", {}, False, "eth0"),
        (["lo"], "same", {}, False, "PID 1"),
        (["lo"], "other", {}, True, "differs from PID 1"),
        (["lo"], None, {"40": "same", "30": "other"}, True, "ancestor PID 30"),
        (["lo"], None, {"40": "same"}, False, "cannot prove"),
        (["lo", "veth0"], None, {"30": "other"}, False, "veth0"),
    ],
)
def test_netns_status_logic(
    tmp_path: Path,
    ifaces: list[str],
    pid1: str | None,
    ancestors: dict[str, str],
    expected: bool,
    why: str,
) -> None:
    private, reason = netns_status(str(_fake_proc(tmp_path, ifaces, pid1, ancestors)))
    assert private is expected
    assert why in reason


def test_real_netns_status_here() -> None:
    private, reason = netns_status()
    with open("/proc/self/net/dev") as f:
        only_lo = [ln.split(":")[0].strip() for ln in f.read().splitlines()[2:]] == ["lo"]
    if not only_lo:
        assert private is False and "non-loopback" in reason


@pytest.fixture
def no_sockets(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*a: object, **k: object) -> None:
        raise AssertionError("a socket was opened")

    monkeypatch.setattr(socket, "socket", refuse)
    monkeypatch.setattr(socket, "getaddrinfo", refuse)


def test_udp_multicast_refused_in_main_namespace(no_sockets: None) -> None:
    if in_private_netns():
        pytest.skip("pytest itself runs inside a private network namespace")
    for channel in (None, DEFAULT_UDP_CHANNEL, "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"):
        with pytest.raises(BusUnavailable) as info:
            open_bus("udp_multicast", channel)
        assert "\n" not in str(info.value) and "refused" in str(info.value)


def test_udp_multicast_from_python_can_config_also_refused(
    no_sockets: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    if in_private_netns():
        pytest.skip("pytest itself runs inside a private network namespace")
    monkeypatch.setenv("CAN_INTERFACE", "udp_multicast")
    monkeypatch.setenv("CAN_CHANNEL", DEFAULT_UDP_CHANNEL)
    with pytest.raises(BusUnavailable, match="refused"):
        open_bus(None, None)


# --------------------------------------------------------------------------- transport choice


def test_choose_transport_branches(monkeypatch: pytest.MonkeyPatch) -> None:
    """The one chooser (stickslip_sim.harness.launch) over the one probe
    (stickslip_fw.runtime.netns)."""
    from stickslip_sim.harness import launch

    monkeypatch.delenv(netns.REEXEC_ENV, raising=False)
    monkeypatch.setattr(launch, "_have_vcan0", lambda: True)
    assert launch.choose_transport().interface == "socketcan"
    assert launch.choose_transport("udp_multicast").interface != "socketcan"
    monkeypatch.setattr(launch, "_have_vcan0", lambda: False)
    with pytest.raises(RuntimeError, match="no CAN"):
        launch.choose_transport("socketcan")
    monkeypatch.setattr(busmod, "in_private_netns", lambda: True)
    t = launch.choose_transport()
    assert (t.interface, t.channel) == ("udp_multicast", DEFAULT_UDP_CHANNEL)
    monkeypatch.setattr(busmod, "in_private_netns", lambda: False)
    monkeypatch.setattr(netns, "can_make_netns", lambda: True)
    t = launch.choose_transport()
    assert t.interface == "udp_multicast" and "re-executing" in t.reason
    assert launch.choose_transport("lockstep").interface == "lockstep"
    monkeypatch.setattr(netns, "can_make_netns", lambda: False)
    assert launch.choose_transport().interface == "lockstep"
    with pytest.raises(RuntimeError, match="namespace"):
        launch.choose_transport("udp_multicast")


def test_choose_transport_here_is_consistent() -> None:
    from stickslip_sim.harness import launch

    t = launch.choose_transport()
    assert t.reason
    if HAS_CAN and _has_vcan0():
        assert (t.interface, t.channel) == ("socketcan", "vcan0")
    elif in_private_netns() or netns.can_make_netns():
        assert t.interface == "udp_multicast"
    else:
        assert t.interface == "lockstep"


# --------------------------------------------------------------------------- udp_multicast, netns

ECHO = textwrap.dedent(
    """
    import json, sys
    import can
    from stickslip_fw.runtime.bus import open_bus
    bus = open_bus("udp_multicast", None)
    own_leaked = 0
    n = 0
    while True:
        m = bus.recv(5.0)
        if m is None:
            break
        if m.arbitration_id == 0x101:
            own_leaked += 1          # our own reply coming back: must be filtered
        elif m.arbitration_id == 0x100:
            bus.send(can.Message(arbitration_id=0x101, data=m.data, is_extended_id=False))
            n += 1
        elif m.arbitration_id == 0x1FF:
            break
    print(json.dumps({"echoed": n, "own_leaked": own_leaked, "own_echoes": bus.own_echoes}))
    bus.shutdown()
    """
)

PING = textwrap.dedent(
    """
    import json, statistics, subprocess, sys, time
    import can
    from can.interfaces.udp_multicast import UdpMulticastBus
    from stickslip_fw.runtime.bus import (DEFAULT_UDP_CHANNEL, EchoFilteringUdpMulticastBus,
                                        in_private_netns, open_bus)
    assert in_private_netns()
    out = {}

    # 1. plain python-can: a bus hears its own frame, marked is_rx=True, kernel wall-clock stamp
    raw = UdpMulticastBus(DEFAULT_UDP_CHANNEL)
    raw.send(can.Message(arbitration_id=0x7AA, data=b"\\x01", is_extended_id=False))
    m = raw.recv(1.0)
    out["raw_own_echo"] = m is not None and m.arbitration_id == 0x7AA
    out["raw_is_rx"] = bool(m and m.is_rx)
    out["raw_ts_minus_time"] = (m.timestamp - time.time()) if m else None
    raw.shutdown()

    # 2. receive_own_messages=True: own frame with is_rx=False
    b2 = open_bus("udp_multicast", None, receive_own_messages=True)
    b2.send(can.Message(arbitration_id=0x7AB, is_extended_id=False))
    m = b2.recv(1.0)
    out["own_is_rx"] = None if m is None else m.is_rx
    out["own_channel"] = None if m is None else m.channel
    b2.shutdown()

    # 3. one way, two buses in this process (send + receive + unpack)
    a, b = open_bus("udp_multicast", None), open_bus("udp_multicast", None)
    one = []
    for k in range(300):
        t0 = time.perf_counter_ns()
        a.send(can.Message(arbitration_id=0x7AC, data=b"12345678", is_extended_id=False))
        assert b.recv(1.0) is not None
        one.append(time.perf_counter_ns() - t0)
        assert a.recv(0) is None  # a's own echo is dropped
    out["inproc_one_way_median_us"] = statistics.median(one) / 1e3
    a.shutdown(); b.shutdown()

    # 4. cross-process ping-pong
    bus = open_bus("udp_multicast", None)
    out["type"] = type(bus).__name__
    child = subprocess.Popen([sys.executable, "-c", sys.argv[1]], stdout=subprocess.PIPE, text=True)
    own_seen = 0

    def ping(seq, timeout):
        global own_seen
        t0 = time.perf_counter_ns()
        bus.send(can.Message(arbitration_id=0x100, data=seq.to_bytes(4, "little"),
                             is_extended_id=False))
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            r = bus.recv(left)
            if r is None:
                break
            if r.arbitration_id == 0x100:
                own_seen += 1
            elif r.arbitration_id == 0x101 and int.from_bytes(r.data, "little") == seq:
                return time.perf_counter_ns() - t0
        return None

    deadline = time.monotonic() + 10
    while ping(0xFFFFFF, 0.05) is None:       # wait for the echo child to be listening
        assert time.monotonic() < deadline, "echo child never answered"
    rtts = [ping(k, 1.0) for k in range(500)]
    bus.send(can.Message(arbitration_id=0x1FF, is_extended_id=False))
    child_out = json.loads(child.communicate(timeout=10)[0].strip().splitlines()[-1])
    ok = [r for r in rtts if r is not None]
    out.update(lost=len(rtts) - len(ok), median_us=statistics.median(ok) / 1e3,
               p99_us=sorted(ok)[int(0.99 * len(ok))] / 1e3, own_seen=own_seen,
               own_echoes=bus.own_echoes, child=child_out)
    bus.shutdown()
    print(json.dumps(out))
    """
)


@pytest.mark.hil
@pytest.mark.skipif(
    not netns.can_make_netns(),
    reason="cannot create a network namespace here (need root/user namespaces, unshare, ip)",
)
def test_udp_multicast_round_trip_in_private_netns() -> None:
    cmd = netns.enter_private_netns_cmd([sys.executable, "-c", PING, ECHO])
    load = HostLoad()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    load.stop()
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    print("udp_multicast in netns:", out)
    # python-can's own behaviour that the wrapper exists for
    assert out["raw_own_echo"] is True and out["raw_is_rx"] is True
    assert abs(out["raw_ts_minus_time"]) < 1.0  # kernel CLOCK_REALTIME receive stamp
    # own frames: delivered with is_rx False on request, channel = the group
    assert out["own_is_rx"] is False and out["own_channel"] == DEFAULT_UDP_CHANNEL
    # the filtered bus never hands back its own frames, on either side
    assert out["type"] == "EchoFilteringUdpMulticastBus"
    assert out["own_seen"] == 0 and out["child"]["own_leaked"] == 0
    assert out["own_echoes"] >= 500 and out["child"]["own_echoes"] >= 500
    assert out["lost"] == 0 and out["child"]["echoed"] >= 500
    assert out["median_us"] > 0
    timing_claim(load, "median round trip < 5 ms", out["median_us"] < 5_000,
                 f"median {out['median_us']:.0f} us")
