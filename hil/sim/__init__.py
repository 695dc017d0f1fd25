"""Simulated bench: plant (motor, gear, encoder, friction), samples (contact
models) and the simulated amplifier that speaks firmware_protocol."""
