"""Host side of the link: transports (python-can, pyserial) and the amplifier driver.

``hil.drivers.transports``   CanTransport, SerialTransport, open_transport
``hil.drivers.amplifier``    AmplifierDriver, Telemetry, DeviceIdentity, LinkStats
``hil.drivers.link_config``  LinkConfig (configs/links/*.toml), load_link
``hil.drivers.errors``       typed AmplifierFaultError subclasses, fault_error
"""
