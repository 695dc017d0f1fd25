"""The simulated amplifier in this process, on python-can's ``virtual`` bus.

::

    with InProcessAmplifier(sample="hard_springs", rate_hz=1000.0) as sim:
        with sim.driver() as drv:          # AmplifierDriver over a real python-can VirtualBus
            drv.connect(); drv.enable()
            tel = drv.exchange(0.01)

By default the amplifier runs cooperatively: the host transport calls the
amplifier's ``pump`` before each receive, so host, bus and amplifier share one
thread (no GIL hand-off, deterministic, faster than real time in lockstep).
``threaded=True`` runs it in its own thread instead (real-time mode, as a
separate device would).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import can

from hil.drivers.amplifier import AmplifierDriver
from hil.drivers.transports import CanTransport
from hil.sim.amp_config import AmplifierConfig
from hil.sim.amplifier import Plant
from hil.sim.c_amplifier import amplifier_class
from hil.sim.faults import FaultInjection
from hil.sim.ports import AmpServer, BusPort, accept_broadcast

_channel_ids = itertools.count(1)


def make_gripper(
    sample: str = "hard_springs",
    rate_hz: float = 1000.0,
    seed: int = 0,
    *,
    motor_path: str | None = None,
    samples_path: str | None = None,
) -> Any:
    """The lead's simulated plant (hil.sim.plant.SimulatedGripper) for one Table 2 sample."""
    from hil.errors import UsageError
    from hil.sim.plant import SimulatedGripper, load_plant_config
    from hil.sim.samples import load_samples

    samples = load_samples(samples_path)
    if sample not in samples:
        raise UsageError(f"unknown sample '{sample}' (known: {', '.join(sorted(samples))})")
    return SimulatedGripper(load_plant_config(motor_path), samples[sample], 1.0 / rate_hz, seed=seed)


class InProcessAmplifier:
    """A simulated amplifier serving a fresh ``virtual`` channel of this process."""

    def __init__(
        self,
        plant: Plant | None = None,
        config: AmplifierConfig | None = None,
        *,
        sample: str = "hard_springs",
        rate_hz: float | None = None,
        time_mode: str = "lockstep",
        inject: FaultInjection | None = None,
        seed: int = 0,
        threaded: bool = False,
        clock: Callable[[], float] | None = None,
        channel: str | None = None,
        protocol_major: int | None = None,
        firmware: str = "python",
    ) -> None:
        """``firmware``: "python" (SimulatedAmplifier) or "c" (the C reference core)."""
        cfg = config or AmplifierConfig()
        if rate_hz is not None:
            cfg = cfg.model_copy(update={"rate_hz": rate_hz})
        self.config = cfg
        self.plant = plant if plant is not None else make_gripper(sample, cfg.rate_hz, seed)
        kw: dict[str, Any] = {}
        if clock is not None:
            kw["clock"] = clock
        if protocol_major is not None:
            kw["protocol_major"] = protocol_major
        self.amp = amplifier_class(firmware)(self.plant, cfg, time_mode=time_mode, inject=inject,
                                             **kw)
        self.channel = channel or f"hil-sim-{next(_channel_ids)}"
        self.node_id = cfg.node_id
        port = BusPort(can.Bus(interface="virtual", channel=self.channel), cfg.node_id)
        if firmware == "c":
            accept_broadcast(port)
        self.server = AmpServer(self.amp, port)
        self.threaded = threaded
        if threaded:
            self.server.start()

    def transport(self) -> CanTransport:
        """A host transport on the same channel (pumping the amplifier unless threaded)."""
        t = CanTransport(self.node_id, interface="virtual", channel=self.channel)
        if not self.threaded:
            # one frame per pump: the host's receive loop pumps again while it waits, and
            # the usual case (one command in, one telemetry out) skips an empty read
            pump = self.server.pump
            t.attach_peer(lambda: pump(1))
        return t

    def driver(self, **kwargs: Any) -> AmplifierDriver:
        kwargs.setdefault("rate_hz", self.config.rate_hz)
        return AmplifierDriver(self.transport(), **kwargs)

    def close(self) -> None:
        self.server.close()

    def __enter__(self) -> InProcessAmplifier:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
