"""The simulated amplifier as its own process: ``python -m hil.sim.serve --serve ...``.

The library entry point behind ``hil sim-amp`` (tools/sim_amp.py only registers it) and
behind :class:`hil.runtime.simamp.SimAmpProcess`, so library code never starts the CLI
package. It prints ONE line on stdout, flushed, once it is ready: the pty path
(``--serve slcan`` / ``serial``) or ``HOST:PORT`` (``--serve socketcand``), or the
python-can channel (``--serve can``). Everything else goes to stderr. SIGTERM or
SIGINT stops it cleanly with the torque off.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from typing import Any

from hil.argtypes import OneLineParser, finite_float, int_range
from hil.errors import HilError, UsageError

SERVE_CHOICES = ("slcan", "socketcand", "serial", "can", "virtual")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``hil sim-amp`` / ``python -m hil.sim.serve``."""
    p.add_argument("--serve", choices=SERVE_CHOICES, required=True, help="link to serve")
    p.add_argument("--port", type=int_range(0, 65535), default=0,
                   help="socketcand: TCP port on --host (0: a free one, printed)")
    p.add_argument("--host", default="127.0.0.1", help="socketcand: address to listen on")
    p.add_argument("--channel", default=None,
                   help="socketcand: bus name the client opens (default can0); "
                        "can: python-can channel (e.g. vcan0)")
    p.add_argument("--interface", default="socketcan", help="can: python-can interface")
    p.add_argument("--slcan-tcp", action="store_true",
                   help="slcan: serve on 127.0.0.1 (prints socket://HOST:PORT, a pyserial URL "
                        "python-can's slcan opens as its channel) instead of a pty")
    p.add_argument("--bitrate", type=int_range(10_000, 1_000_000), default=1_000_000,
                   help="slcan: bitrate of the simulated bus [bit/s] (the host must select it)")
    p.add_argument("--config", default=None, help="amplifier config (default configs/amplifier.toml)")
    p.add_argument("--sample", default="hard_springs",
                   help="Table 2 sample in the gripper at start (a host on a simulated link "
                        "sets the one its --sample names)")
    p.add_argument("--samples", default=None,
                   help="samples file (default: the packaged configs/samples/table2.toml)")
    p.add_argument("--seed", type=int_range(0, 2**32 - 1), default=0, help="plant noise seed")
    p.add_argument("--node-id", type=int_range(1, 31), default=None, help="node id (default from config)")
    p.add_argument("--time-mode", choices=("lockstep", "realtime"), default=None)
    p.add_argument("--rate-hz", type=finite_float(100, 20_000), default=None, help="control period rate [Hz]")
    p.add_argument("--watchdog-ms", type=finite_float(0, 1000), default=None,
                   help="command watchdog [ms] (default max(3 periods, 5 ms))")
    p.add_argument("--torque-limit-nm", type=finite_float(0, 100, lo_open=True),
                   default=None, help="motor-side limit [Nm]")
    p.add_argument("--inject", default="",
                   help="fault injection, e.g. drop=0.01,delay_ms=2,duplicate=0.001,corrupt=0.01,"
                        "freeze_encoder_after_s=1,mute_after_s=2,fault_after_s=1,fault_code=6")
    p.add_argument("--protocol-major", type=int_range(0, 255), default=None,
                   help="announce this protocol major version (test a host against old firmware)")
    p.add_argument("--garbage", action="store_true",
                   help="answer every input with random bytes (a device that is not an amplifier)")
    p.add_argument("--spin-us", type=finite_float(0, 1e6), default=None,
                   help="after answering, poll this long before sleeping [us]; default 300 in "
                        "lockstep (the host's next command follows within microseconds), 0 in "
                        "realtime (it comes a period later: spinning would only take CPU)")
    p.add_argument("--firmware", choices=("python", "c"), default="python",
                   help="amplifier implementation: the Python simulated amplifier, or the C "
                        "reference core (firmware_protocol/c, compiled with the system C "
                        "compiler on first use) on the same plant")
    p.add_argument("--self-test-cycles", type=int_range(1, 10_000_000), default=2000,
                   help="virtual: lockstep exchanges of the in-process self-test")


def _amplifier(args: argparse.Namespace):  # -> SimulatedAmplifier
    from hil.sim.amp_config import load_amplifier_config
    from hil.sim.c_amplifier import amplifier_class
    from hil.sim.faults import FaultInjection
    from hil.sim.simplant import PlantFactory

    cfg = load_amplifier_config(args.config)
    update: dict[str, Any] = {}
    if args.node_id is not None:
        update["node_id"] = args.node_id
    if args.rate_hz is not None:
        update["rate_hz"] = args.rate_hz
    if args.time_mode is not None:
        update["time_mode"] = args.time_mode
    if args.watchdog_ms is not None:
        if not (args.watchdog_ms == 0 or 0.1 <= args.watchdog_ms <= 1000):
            raise UsageError(
                "--watchdog-ms: must be 0 (default: max(3 periods, 5 ms)) or within the "
                f"protocol's 0.1 .. 1000 ms, got {args.watchdog_ms:g}")
        update["watchdog_timeout_s"] = args.watchdog_ms * 1e-3
    if args.torque_limit_nm is not None:
        update["torque_limit_nm"] = args.torque_limit_nm
    if update:
        from hil.config import validate
        from hil.sim.amp_config import AmplifierConfig

        cfg = validate(AmplifierConfig, {**cfg.model_dump(), **update}, "command line")
    inject = FaultInjection.parse(args.inject)
    # compile the plant before announcing readiness (numba caches, but the first call loads)
    factory = PlantFactory(args.sample, samples_path=args.samples, seed=args.seed)
    factory.build(cfg.rate_hz).step(0.0)
    plant = factory.build(cfg.rate_hz)
    kw: dict[str, Any] = {}
    if args.protocol_major is not None:
        kw["protocol_major"] = args.protocol_major
    if args.firmware == "c":
        from firmware_protocol.cbuild import FirmwareBuildError

        try:
            return amplifier_class("c")(plant, cfg, inject=inject, plant_factory=factory, **kw)
        except FirmwareBuildError as exc:
            raise UsageError(f"--firmware c: {exc}") from None
    # the Python amplifier also takes the simulation-only parameters (rate, sample, reset)
    return amplifier_class("python")(plant, cfg, inject=inject, plant_factory=factory, **kw)


class _GarbagePort:
    """Wraps a port: whatever arrives is answered with random bytes, nothing is decoded."""

    def __init__(self, inner: Any, write_raw: Any, seed: int) -> None:
        import random

        self.inner = inner
        self.write_raw = write_raw
        self.rng = random.Random(seed)
        self.description = inner.description

    def read_frames(self, max_frames: int = 0) -> list:
        data = self.inner.pty.read() if hasattr(self.inner, "pty") else b""
        if data:
            self.write_raw(bytes(self.rng.randrange(256) for _ in range(24)))
        return []

    def write_frame(self, *a: Any) -> None:
        pass

    def write_corrupt(self, *a: Any) -> None:
        pass

    def wait(self, timeout_s: float) -> None:
        self.inner.wait(timeout_s)

    def close(self) -> None:
        self.inner.close()


def _port(args: argparse.Namespace, node_id: int) -> tuple[Any, str]:
    if args.serve == "slcan":
        from hil.sim.slcan_server import SlcanServer

        port = SlcanServer(node_id, bus_bitrate=args.bitrate, tcp=args.slcan_tcp)
        if args.garbage:
            return _GarbagePort(port, port.pty.write, args.seed), port.path
        return port, port.path
    if args.serve == "serial":
        from hil.sim.serial_server import SerialServer

        if args.firmware == "c":
            from firmware_protocol.clib import CDeframer, c_frame

            port = SerialServer(node_id, deframer=CDeframer(), framer=c_frame)
        else:
            port = SerialServer(node_id)
        if args.garbage:
            return _GarbagePort(port, port.pty.write, args.seed), port.path
        return port, port.path
    if args.serve == "socketcand":
        from hil.sim.socketcand_server import SocketcandServer

        if args.garbage:
            raise UsageError("--garbage serves a pty: use it with --serve slcan or serial")
        try:
            port = SocketcandServer(node_id, args.host, args.port, args.channel or "can0")
        except OSError as exc:
            raise UsageError(f"cannot listen on {args.host}:{args.port}: {exc.strerror}") from None
        return port, f"{port.host}:{port.port}"
    if args.serve == "can":
        import can

        from hil.sim.ports import BusPort

        if not args.channel:
            raise UsageError("--serve can needs --channel (e.g. vcan0)")
        try:
            bus = can.Bus(interface=args.interface, channel=args.channel)
        except Exception as exc:
            raise UsageError(f"cannot open {args.interface} {args.channel}: {exc}") from None
        return BusPort(bus, node_id), f"{args.interface}:{args.channel}"
    raise UsageError(f"unknown --serve {args.serve}")


def _self_test(args: argparse.Namespace, amp: Any) -> int:
    """--serve virtual: the amplifier and a host driver in this process, lockstep."""
    import can

    from firmware_protocol.enums import ParamId
    from hil.drivers.amplifier import AmplifierDriver
    from hil.drivers.transports import CanTransport
    from hil.sim.ports import AmpServer, BusPort

    channel = args.channel or "hil-sim-self-test"
    if args.watchdog_ms is None:
        # one process shares the CPU with the host: a 5 ms watchdog would trip on the
        # first scheduler stall of a loaded machine, which says nothing about the protocol
        amp.params[ParamId.WATCHDOG_TIMEOUT_US] = 1_000_000
        amp._apply_params()
    server = AmpServer(amp, BusPort(can.Bus(interface="virtual", channel=channel), amp.cfg.node_id))
    transport = CanTransport(amp.cfg.node_id, interface="virtual", channel=channel)
    transport.attach_peer(lambda: server.pump(1))
    print(f"virtual:{channel}", flush=True)
    with AmplifierDriver(transport, rate_hz=amp.cfg.rate_hz, telemetry_timeout_s=1.0) as drv:
        ident = drv.connect()
        drv.enable()
        t0 = time.perf_counter()
        for _ in range(args.self_test_cycles):
            drv.exchange(0.0)
        dt = time.perf_counter() - t0
    server.close()
    n = max(args.self_test_cycles, 1)
    print(
        f"self-test: {ident}; {args.self_test_cycles} lockstep exchanges, "
        f"{dt / n * 1e6:.1f} us each; amplifier {amp.state.name}, torque free: {amp.torque_free}",
        file=sys.stderr,
    )
    return 0


def run(args: argparse.Namespace) -> int:
    from hil.sim.ports import AmpServer

    if args.port and args.serve != "socketcand":
        raise UsageError(f"--port is the socketcand TCP port; --serve {args.serve} prints its "
                         "own address")

    amp = _amplifier(args)
    if args.serve == "virtual":
        return _self_test(args, amp)
    port, address = _port(args, amp.cfg.node_id)
    if args.firmware == "c":
        from hil.sim.ports import accept_broadcast

        accept_broadcast(port)
    server = AmpServer(amp, port)
    stopping = {"flag": False}

    def stop(signum: int, frame: Any) -> None:
        stopping["flag"] = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(address, flush=True)
    print(
        f"sim-amp: {port.description}; firmware {args.firmware}, node {amp.cfg.node_id}, "
        f"{amp.time_mode}, "
        f"{amp.cfg.rate_hz:g} Hz, watchdog {amp.watchdog_s * 1e3:g} ms, sample {args.sample} "
        "(the host may set rate, sample and watchdog)",
        file=sys.stderr,
        flush=True,
    )
    spin_us = args.spin_us if args.spin_us is not None else (
        300.0 if amp.time_mode == "lockstep" else 0.0)
    try:
        server.serve_forever(stop=lambda: stopping["flag"], spin_s=max(spin_us, 0.0) * 1e-6)
    finally:
        port.close()
        print(
            f"sim-amp: stopped, torque free: {amp.torque_free}; {amp.rx_frames} frames in, "
            f"{amp.tx_frames} out, {amp.steps} plant steps, {amp.watchdog_trips} watchdog trips",
            file=sys.stderr,
            flush=True,
        )
    if stopping["flag"]:
        # stopped by SIGTERM/SIGINT with the torque off and the port closed: leave now.
        # The interpreter's own teardown (numba, scipy) takes 1-2 s, past the 0.5 s a
        # supervisor of this process may wait.
        sys.stdout.flush()
        os._exit(0)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.sim.serve``: one line on stderr and exit 2 on a user error."""
    parser = OneLineParser(prog="python -m hil.sim.serve", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except HilError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
